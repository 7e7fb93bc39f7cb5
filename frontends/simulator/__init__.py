"""Scenario simulator: writes spec logs of robots with drifting odometry watching pedestrians and cones.

A scenario (:class:`ScenarioConfig`, YAML; presets ``static`` and ``mobile`` replicate the MOTLEE paper's
experiments in a 10 x 10 m room) is simulated frame by frame:

* ``robots``: true robot motion (stationary, circles, waypoint polylines);
* ``odometry``: dead reckoning with distance/rotation-proportional noise and a gyro bias, and the
  first-order covariance of its error;
* ``pedestrians``: real ETH/UCY trajectory segments chained inside the arena (or a synthetic walker), the
  pedestrians keeping a minimum distance from each other;
* ``sensors``: field of view, range, person-person occlusion, range-dependent noise, misses, false alarms;
* ``world``: random streams, cones, initial-alignment belief; ``simulate``: the loop and the log writer.
* ``families``: scenario families, presets whose settings are drawn per seed from ranges
  (``families/*.yaml``); ``benchmark``: the logs of ``motlee-graph benchmark``, cached by content.

Usage::

    from frontends.simulator import simulate
    result = simulate("mobile", seed=0, out_path="mobile.mcap")

or ``motlee-graph simulate --scenario mobile --seed 0 --out mobile.mcap``.
"""

from .config import ScenarioConfig, load_scenario, preset_names, preset_path, scenario_from_mapping
from .simulate import Motion, PairDrift, SimulationResult, simulate, simulate_motion, simulate_seeds

__all__ = [
    "Motion",
    "PairDrift",
    "ScenarioConfig",
    "SimulationResult",
    "load_scenario",
    "preset_names",
    "preset_path",
    "scenario_from_mapping",
    "simulate",
    "simulate_motion",
    "simulate_seeds",
]
