"""The typed, validated configuration of a run: its sections (:mod:`.sections`), the loader that turns YAML
into them and back (:mod:`.loader`), and the bundled configs (``bundled/*.yaml``, ``--config NAME``)."""

from .loader import ConfigError, dump_yaml, from_mapping, load_yaml, replace_path, require, to_mapping
from .sections import (
    AlignmentConfig,
    ArunConfig,
    Config,
    CorrespondenceConfig,
    GraphConfig,
    MappingConfig,
    NodeConfig,
    SmootherConfig,
    TeamConfig,
    TrackerConfig,
    TrustConfig,
    bundled_configs,
    config_file,
    load_config,
)

__all__ = [
    "AlignmentConfig",
    "ArunConfig",
    "Config",
    "ConfigError",
    "CorrespondenceConfig",
    "GraphConfig",
    "MappingConfig",
    "NodeConfig",
    "SmootherConfig",
    "TeamConfig",
    "TrackerConfig",
    "TrustConfig",
    "bundled_configs",
    "config_file",
    "dump_yaml",
    "from_mapping",
    "load_config",
    "load_yaml",
    "replace_path",
    "require",
    "to_mapping",
]
