"""Scoring of replay outputs against ground truth: the log spec's scoring protocol.

``evaluate(LOG, OUT)`` returns an :class:`EvaluationResult` with per-robot CLEAR MOT metrics (motmetrics),
team figures, sliding-window MOTA and alignment errors; ``format_table`` renders it as text and
``EvaluationResult.to_dict`` as strict JSON. The maths lives in pure functions (``frame_matches``,
``window_mota``, ``alignment_errors``, ...) that can be used on their own.

Names load on first use (PEP 562): the scoring needs motmetrics and pandas, which take a second to import,
and ``motlee-graph info`` (:mod:`.summary`) or the groundtruth method (:mod:`.groundtruth`) need neither.
"""

import importlib
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from .alignment import NEES_BOUND, AlignmentErrors, AlignmentStats, alignment_errors, alignment_stats, is_singular
    from .mot import (
        MOT_METRICS,
        FrameCounts,
        FrameMatch,
        WindowSeries,
        frame_event_counts,
        frame_matches,
        mot_summary,
        window_mota,
    )
    from .protocol import ODOMETRY_TOLERANCE, IncompleteOutputError, LogMismatchError, evaluate
    from .report import format_table
    from .results import (
        AlignmentSample,
        EvaluationResult,
        MotMetrics,
        PairAlignment,
        RobotEvaluation,
        TeamEvaluation,
        WindowStats,
    )

_MODULE_OF = {
    "NEES_BOUND": "alignment",
    "AlignmentErrors": "alignment",
    "AlignmentStats": "alignment",
    "alignment_errors": "alignment",
    "alignment_stats": "alignment",
    "is_singular": "alignment",
    "MOT_METRICS": "mot",
    "FrameCounts": "mot",
    "FrameMatch": "mot",
    "WindowSeries": "mot",
    "frame_event_counts": "mot",
    "frame_matches": "mot",
    "mot_summary": "mot",
    "window_mota": "mot",
    "ODOMETRY_TOLERANCE": "protocol",
    "IncompleteOutputError": "protocol",
    "LogMismatchError": "protocol",
    "evaluate": "protocol",
    "format_table": "report",
    "AlignmentSample": "results",
    "EvaluationResult": "results",
    "MotMetrics": "results",
    "PairAlignment": "results",
    "RobotEvaluation": "results",
    "TeamEvaluation": "results",
    "WindowStats": "results",
}

__all__ = [
    "MOT_METRICS",
    "NEES_BOUND",
    "ODOMETRY_TOLERANCE",
    "AlignmentErrors",
    "AlignmentSample",
    "AlignmentStats",
    "EvaluationResult",
    "FrameCounts",
    "FrameMatch",
    "IncompleteOutputError",
    "LogMismatchError",
    "MotMetrics",
    "PairAlignment",
    "RobotEvaluation",
    "TeamEvaluation",
    "WindowSeries",
    "WindowStats",
    "alignment_errors",
    "alignment_stats",
    "evaluate",
    "format_table",
    "frame_event_counts",
    "frame_matches",
    "is_singular",
    "mot_summary",
    "window_mota",
]


def __getattr__(name: str):
    module = _MODULE_OF.get(name)
    if module is None:
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
    return getattr(importlib.import_module(f".{module}", __name__), name)
