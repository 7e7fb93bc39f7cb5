"""Are a peer's numbers usable? Value checks of robot-to-robot messages, beyond their shapes.

The wire decoder (:mod:`motlee_graph.transport.wire`) guarantees shapes and finiteness; a message can still
decode and carry values that no honest robot sends and that would poison or crash the receiver: a
negative-definite information matrix, a covariance that is not symmetric or not positive definite,
coordinates of 1e300 m, negative track counts, a landmark last seen after its map was made.
:func:`message_problem` names the first such value, or returns None for a usable message. It is a pure
function of the message (stamps against the receiver's clock are :mod:`motlee_graph.runtime.peers`' part).

Bounds (every honest value is far inside them; they exist so that products and inverses of accepted values
stay finite in float64):

* positions, measurements, odometry x/y: ``|v| <= MAX_COORDINATE`` (1e6 m); headings ``|theta| <= MAX_ANGLE``;
  velocities ``|v| <= MAX_SPEED`` (1e3 m/s);
* covariances [m^2, and (m/s)^2 for velocities]: symmetric to a relative 1e-9 and eigenvalues in
  ``(0, MAX_VARIANCE]`` for track covariances (the receiver may invert them), ``[-tol, MAX_VARIANCE]`` for the
  others (an odometry covariance starts at zero); information matrices likewise in ``[-tol, MAX_INFORMATION]``;
* information vectors ``|u| <= MAX_INFORMATION * MAX_COORDINATE``; bias loadings ``|L| <= sqrt(MAX_VARIANCE)``;
* counts (hits, staleness, recency, observation counts): ``0 <= c <= MAX_COUNT`` (recency >= 1).

Each check costs O(n) in the message's rows (batched 2x2, 3x3 or 4x4 eigenvalues).
"""

from __future__ import annotations

import numpy as np

from .messages import Hello, MapShare, TrackExchange

__all__ = [
    "MAX_ANGLE",
    "MAX_COORDINATE",
    "MAX_COUNT",
    "MAX_INFORMATION",
    "MAX_SPEED",
    "MAX_VARIANCE",
    "message_problem",
]

MAX_COORDINATE = 1e6
MAX_ANGLE = 1e3
MAX_SPEED = 1e3
MAX_VARIANCE = 1e12
MAX_INFORMATION = 1e12
MAX_COUNT = 2**31
_SYMMETRY = 1e-9  # relative: honest matrices are symmetric up to rounding of the transforms
_PSD = 1e-9  # relative: a PSD matrix computed in float64 may show eigenvalues of -eps * its norm


class _Bad(Exception):
    """The first unusable value of a message (internal; :func:`message_problem` returns its text)."""


def _bounded(values, limit: float, what: str) -> None:
    array = np.asarray(values, dtype=np.float64)
    if array.size == 0:
        return
    if not np.all(np.isfinite(array)):
        raise _Bad(f"{what}: non-finite value")
    worst = float(np.max(np.abs(array)))
    if worst > limit:
        raise _Bad(f"{what}: magnitude {worst:.3g} exceeds {limit:.3g}")


def _matrices(stack, what: str, *, upper: float, definite: bool) -> None:
    """Every matrix of the (n, k, k) ``stack`` is symmetric with eigenvalues in [0 or >0, ``upper``]."""
    stack = np.asarray(stack, dtype=np.float64)
    if stack.shape[0] == 0:
        return
    _bounded(stack, upper, what)
    scale = np.max(np.abs(stack), axis=(1, 2))
    asymmetry = np.max(np.abs(stack - np.swapaxes(stack, 1, 2)), axis=(1, 2))
    bad = asymmetry > _SYMMETRY * scale
    if bad.any():
        raise _Bad(f"{what}[{int(np.flatnonzero(bad)[0])}]: not symmetric")
    eigenvalues = np.linalg.eigvalsh(0.5 * (stack + np.swapaxes(stack, 1, 2)))
    low = eigenvalues[:, 0]
    bad = low <= 0 if definite else low < -_PSD * scale
    if bad.any():
        index = int(np.flatnonzero(bad)[0])
        kind = "positive definite" if definite else "positive semi-definite"
        raise _Bad(f"{what}[{index}]: not {kind} (smallest eigenvalue {low[index]:.3g})")


def _counts(values, what: str, low: int = 0) -> None:
    array = np.asarray(values, dtype=np.int64)
    if array.size and (array.min() < low or array.max() > MAX_COUNT):
        raise _Bad(f"{what}: counts must be in [{low}, {MAX_COUNT}], got [{array.min()}, {array.max()}]")


def _pose(pose, what: str) -> None:
    _bounded([pose.x, pose.y], MAX_COORDINATE, f"{what} position")
    _bounded([pose.theta], MAX_ANGLE, f"{what} heading")


def _stamp(value, what: str) -> None:
    if not np.isfinite(value):
        raise _Bad(f"{what}: non-finite stamp {value}")


def _track_exchange(message: TrackExchange) -> None:
    _stamp(message.stamp, "stamp")
    _bounded(message.states[:, :2], MAX_COORDINATE, "states (position)")
    _bounded(message.states[:, 2:], MAX_SPEED, "states (velocity)")
    _matrices(message.covariances, "covariances", upper=MAX_VARIANCE, definite=True)
    _counts(message.hits, "hits")
    _counts(message.staleness, "staleness")
    observed = np.asarray(message.observed, dtype=bool)
    _bounded(message.info_vectors[observed], MAX_INFORMATION * MAX_COORDINATE, "info_vectors")
    _matrices(message.info_matrices[observed], "info_matrices (measured rows)", upper=MAX_INFORMATION, definite=False)
    _bounded(message.measurements[observed], MAX_COORDINATE, "measurements")
    _matrices(
        message.measurement_covariances[observed],
        "measurement_covariances (measured rows)",
        upper=MAX_VARIANCE,
        definite=False,
    )
    if message.bias_loadings is not None:
        _bounded(message.bias_loadings, np.sqrt(MAX_VARIANCE), "bias_loadings")
    if message.odometry is not None:
        _pose(message.odometry, "odometry")


def _map_share(message: MapShare) -> None:
    _stamp(message.stamp, "stamp")
    _pose(message.odometry, "odometry")
    _matrices(message.odometry_covariance[None], "odometry_covariance", upper=MAX_VARIANCE, definite=False)
    entries = message.landmarks
    if not entries:
        return
    _bounded([e.position for e in entries], MAX_COORDINATE, "landmark positions")
    _matrices(np.array([e.covariance for e in entries]), "landmark covariances", upper=MAX_VARIANCE, definite=False)
    seen = np.array([e.last_seen for e in entries])
    if not np.all(np.isfinite(seen)) or seen.max() > message.stamp + 1e-3:
        raise _Bad("landmark last_seen: not finite, or after the map's own stamp")
    _counts([e.recency for e in entries], "landmark recency", low=1)
    _counts([e.observation_count for e in entries], "landmark observation_count")
    observed = [e for e in entries if e.observation is not None]
    if observed:
        _bounded([e.observation for e in observed], MAX_COORDINATE, "landmark observations")
        covariances = np.array([e.observation_covariance for e in observed])
        _matrices(covariances, "landmark observation covariances", upper=MAX_VARIANCE, definite=False)
    stamps = [e.observation_stamp for e in entries if e.observation_stamp is not None]
    if stamps and (not np.all(np.isfinite(stamps)) or max(stamps) > message.stamp + 1e-3):
        raise _Bad("landmark observation_stamp: not finite, or after the map's own stamp")


def message_problem(message) -> str | None:
    """The first value of ``message`` (a TrackExchange, MapShare or Hello) that no honest robot sends, as
    ``"field: what is wrong"``; None when every value is usable. Never raises for a message of these types."""
    try:
        if isinstance(message, TrackExchange):
            _track_exchange(message)
        elif isinstance(message, MapShare):
            _map_share(message)
        elif isinstance(message, Hello):
            _stamp(message.stamp, "stamp")
        else:
            return f"not a robot message: {type(message).__name__}"
    except _Bad as bad:
        return str(bad)
    except (ValueError, TypeError, OverflowError, np.linalg.LinAlgError) as error:  # e.g. eigvalsh not converging
        return f"unusable values ({type(error).__name__}: {error})"
    return None
