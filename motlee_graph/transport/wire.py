"""The wire format: robot-to-robot messages (:mod:`motlee_graph.transport.messages`) as compact bytes, version 2.

``encode_message(msg) -> bytes`` and ``decode_message(data) -> msg`` for :class:`TrackExchange`,
:class:`MapShare` (with its :class:`LandmarkEntry` rows) and :class:`Hello`. Floats travel as IEEE-754
float64, so every number round-trips bit-exactly: a team that talks over the network computes exactly what
the in-process replay computes.

Layout (all integers and floats little-endian)
----------------------------------------------
Header, 8 bytes::

    magic   2 bytes  b"MG"
    version u8       WIRE_VERSION (2; version 1 is still read)
    type    u8       1 TrackExchange, 2 MapShare, 3 Hello
    length  u32      number of body bytes that follow (the payload is exactly 8 + length bytes)

Building blocks: ``str`` is a u8 byte count and UTF-8 bytes (1-255 bytes); an *id list* is front-coded, each
id as u8 "bytes shared with the previous id", u8 suffix length, suffix bytes (track and landmark ids share
their robot prefix, e.g. ``r1.41``, ``r1.42``); ``bits[n]`` are n booleans packed LSB first into ceil(n/8)
bytes with zero padding; ``varint[n]`` are n zigzag LEB128 integers (any int64, small ones in one byte);
``f64[k]`` are k float64. A symmetric k x k matrix is sent as its upper triangle, row by row (k(k+1)/2
numbers), when every matrix of that field is exactly (bitwise) symmetric; a flag bit says when a field
is sent in full instead, so decoding always restores the exact matrices.

TrackExchange body::

    str sender, str receiver, f64 stamp, u32 n, u8 flags
    with flag 16: f64 odometry[3] (the sender's T_local_body: x, y, theta)
    ids[n], bits observed[n], bits confirmed[n], varint hits[n], varint staleness[n]
    with flag 32: bits coupled[n] (absent: every row is coupled)
    f64 states[n*4], f64 covariances[n*10 | n*16]
    then for the m measured rows (observed, in row order; every row when flag 8 is set):
    f64 info_vectors[m*2], info_matrices[m*3 | m*4], measurements[m*2], measurement_covariances[m*3 | m*4]
    with flag 64: f64 bias_loadings[m*6] (each 2x3 matrix row by row)

    flags: 1 covariances in full, 2 info_matrices in full, 4 measurement_covariances in full,
           8 measurement fields for every row (set only when an unobserved row is not canonical),
           16 the sender's odometry pose follows, 32 some rows are not coupled,
           64 bias loadings follow (version 2 only)

Rows that were not measured are not sent: they decode to the canonical "not observed" values of
:class:`~motlee_graph.transport.messages.TrackExchange` (zero information, NaN measurement, zero covariance
and bias loading).

MapShare body::

    str sender, f64 stamp, f64 odometry[3] (x, y, theta), u8 flags, f64 odometry_covariance[6 | 9], u32 n
    ids[n], bits has_observation[n], bits has_observation_stamp[n]
    f64 positions[n*2], f64 covariances[n*3 | n*4], f64 last_seen[n], varint recency[n],
    varint observation_count[n]
    for the k rows with an observation: f64 observations[k*2], f64 observation_covariances[k*3 | k*4]
    for the j rows with an observation stamp: f64 observation_stamps[j]

    flags: 1 odometry_covariance in full, 2 covariances in full, 4 observation_covariances in full

Hello body::

    str sender, f64 stamp

Decoding checks everything and raises :class:`WireFormatError` (a ``ValueError``) saying what is wrong and
where: magic, version, type, the length field, truncation and trailing bytes, UTF-8, empty or duplicate
ids, more than :data:`MAX_IDS` ids, front-coding, bit padding, varint overflow, unknown flag bits, and
non-finite numbers (only the measurements of unobserved rows may be NaN, and only when flag 8 sends them).

Versioning: a decoder accepts only the versions it knows (:data:`SUPPORTED_VERSIONS`); a change of layout
bumps :data:`WIRE_VERSION` and keeps decoding the older versions. Version 2 added flag 64 (the bias
loadings of a TrackExchange); a version 1 message is a version 2 message without it.
"""

from __future__ import annotations

import struct

import numpy as np

from ..io.messages import Pose
from .messages import Hello, LandmarkEntry, MapShare, TrackExchange

__all__ = [
    "HEADER_SIZE",
    "MAGIC",
    "MAX_IDS",
    "MESSAGE_TYPES",
    "SUPPORTED_VERSIONS",
    "WIRE_VERSION",
    "WireFormatError",
    "decode_message",
    "encode_message",
    "peek_header",
]

MAGIC = b"MG"
WIRE_VERSION = 2
SUPPORTED_VERSIONS = frozenset({1, 2})
TYPE_TRACK_EXCHANGE = 1
TYPE_MAP_SHARE = 2
TYPE_HELLO = 3
MESSAGE_TYPES = {TYPE_TRACK_EXCHANGE: "TrackExchange", TYPE_MAP_SHARE: "MapShare", TYPE_HELLO: "Hello"}
"""Type code -> message class name."""

_HEADER = struct.Struct("<2sBBI")
HEADER_SIZE = _HEADER.size

# TrackExchange flags
_TX_COV_FULL = 1
_TX_INFO_FULL = 2
_TX_MCOV_FULL = 4
_TX_ALL_ROWS = 8
_TX_ODOMETRY = 16
_TX_COUPLED = 32
_TX_BIAS = 64
_TX_FLAGS_V1 = _TX_COV_FULL | _TX_INFO_FULL | _TX_MCOV_FULL | _TX_ALL_ROWS | _TX_ODOMETRY | _TX_COUPLED
_TX_FLAGS = {1: _TX_FLAGS_V1, 2: _TX_FLAGS_V1 | _TX_BIAS}
# MapShare flags
_MS_ODOM_FULL = 1
_MS_COV_FULL = 2
_MS_OBS_FULL = 4
_MS_FLAGS = _MS_ODOM_FULL | _MS_COV_FULL | _MS_OBS_FULL

_MAX_STR = 255
MAX_IDS = 10_000
"""Most track ids in a TrackExchange, and landmark ids in a MapShare (a real frame carries tens): more is
refused by the encoder and the decoder with a :class:`WireFormatError`, before anything is allocated."""
_NAN_BITS = np.array([np.nan]).view(np.uint64)[0]


class WireFormatError(ValueError):
    """Bytes that are not a valid wire message (or a message that cannot be encoded); says what and where."""


# ---------------------------------------------------------------------------------------------- encoding


class _Writer:
    def __init__(self):
        self.parts: list[bytes] = []

    def raw(self, data: bytes) -> None:
        self.parts.append(data)

    def u8(self, value: int) -> None:
        self.parts.append(struct.pack("<B", value))

    def u32(self, value: int) -> None:
        if not 0 <= value < 2**32:
            raise WireFormatError(f"count {value} does not fit in a u32")
        self.parts.append(struct.pack("<I", value))

    def f64(self, values) -> None:
        self.parts.append(np.ascontiguousarray(values, dtype="<f8").tobytes())

    def string(self, text: str, what: str) -> None:
        data = _utf8(text, what)
        self.u8(len(data))
        self.parts.append(data)

    def ids(self, ids, what: str) -> None:
        previous = b""
        for index, text in enumerate(ids):
            data = _utf8(text, f"{what}[{index}]")
            shared = 0
            limit = min(len(previous), len(data))
            while shared < limit and previous[shared] == data[shared]:
                shared += 1
            self.parts.append(struct.pack("<BB", shared, len(data) - shared))
            self.parts.append(data[shared:])
            previous = data

    def bits(self, flags: np.ndarray) -> None:
        self.parts.append(np.packbits(np.asarray(flags, dtype=bool), bitorder="little").tobytes())

    def varints(self, values) -> None:
        out = bytearray()
        for value in np.asarray(values, dtype=np.int64).tolist():
            zigzag = (value << 1) ^ (value >> 63)
            zigzag &= 0xFFFFFFFFFFFFFFFF
            while zigzag >= 0x80:
                out.append((zigzag & 0x7F) | 0x80)
                zigzag >>= 7
            out.append(zigzag)
        self.parts.append(bytes(out))

    def getvalue(self) -> bytes:
        return b"".join(self.parts)


def _utf8(text: str, what: str) -> bytes:
    if not isinstance(text, str) or not text:
        raise WireFormatError(f"{what} must be a non-empty string, got {text!r}")
    data = text.encode("utf-8")
    if len(data) > _MAX_STR:
        raise WireFormatError(f"{what} is {len(data)} bytes of UTF-8; the wire format allows at most {_MAX_STR}")
    return data


def _check_count(n: int, where: str, what: str) -> None:
    if n > MAX_IDS:
        raise WireFormatError(f"{where}: {n} {what}; a message carries at most {MAX_IDS} (wire.MAX_IDS)")


def _symmetric(matrices: np.ndarray) -> bool:
    """Every matrix of the (n, k, k) stack is bitwise symmetric (NaN patterns included)."""
    bits = np.ascontiguousarray(matrices, dtype=np.float64).view(np.uint64)
    return bool(np.array_equal(bits, np.swapaxes(bits, -1, -2)))


_TRIANGLES = {k: np.triu_indices(k) for k in (2, 3, 4)}


def _pack_matrices(matrices: np.ndarray, full: bool) -> np.ndarray:
    k = matrices.shape[-1]
    if full:
        return matrices.reshape(-1)
    rows, cols = _TRIANGLES[k]
    return matrices[..., rows, cols].reshape(-1)


def _unpack_matrices(flat: np.ndarray, n: int, k: int, full: bool) -> np.ndarray:
    if full:
        return flat.reshape(n, k, k)
    rows, cols = _TRIANGLES[k]
    out = np.empty((n, k, k))
    upper = flat.reshape(n, len(rows))
    out[:, rows, cols] = upper
    out[:, cols, rows] = upper
    return out


def _canonical_unobserved(message: TrackExchange, unobserved: np.ndarray) -> bool:
    """Unobserved rows hold exactly zero information, NaN measurements and zero covariances."""
    if not unobserved.any():
        return True
    zeros = [message.info_vectors, message.info_matrices, message.measurement_covariances]
    if message.bias_loadings is not None:
        zeros.append(message.bias_loadings)
    if any(np.ascontiguousarray(a[unobserved]).view(np.uint64).any() for a in zeros):
        return False
    return bool(np.all(np.ascontiguousarray(message.measurements[unobserved]).view(np.uint64) == _NAN_BITS))


def _encode_track_exchange(message: TrackExchange, w: _Writer) -> None:
    n = len(message)
    w.string(message.sender, "sender")
    w.string(message.receiver, "receiver")
    w.f64([message.stamp])
    w.u32(n)
    observed = np.asarray(message.observed, dtype=bool)
    flags = 0
    cov_full = not _symmetric(message.covariances)
    info_full = not _symmetric(message.info_matrices)
    mcov_full = not _symmetric(message.measurement_covariances)
    all_rows = not _canonical_unobserved(message, ~observed)
    flags |= _TX_COV_FULL if cov_full else 0
    flags |= _TX_INFO_FULL if info_full else 0
    flags |= _TX_MCOV_FULL if mcov_full else 0
    flags |= _TX_ALL_ROWS if all_rows else 0
    flags |= _TX_ODOMETRY if message.odometry is not None else 0
    flags |= _TX_COUPLED if message.coupled is not None else 0
    flags |= _TX_BIAS if message.bias_loadings is not None else 0
    w.u8(flags)
    if message.odometry is not None:
        w.f64([message.odometry.x, message.odometry.y, message.odometry.theta])
    _check_count(n, f"TrackExchange from {message.sender}", "track ids")
    if len(set(message.ids)) != n:
        raise WireFormatError(f"TrackExchange from {message.sender}: duplicate track ids")
    w.ids(message.ids, "ids")
    w.bits(observed)
    w.bits(message.confirmed)
    w.varints(message.hits)
    w.varints(message.staleness)
    if message.coupled is not None:
        w.bits(message.coupled)
    w.f64(message.states)
    w.f64(_pack_matrices(message.covariances, cov_full))
    rows = slice(None) if all_rows else observed
    w.f64(message.info_vectors[rows])
    w.f64(_pack_matrices(message.info_matrices[rows], info_full))
    w.f64(message.measurements[rows])
    w.f64(_pack_matrices(message.measurement_covariances[rows], mcov_full))
    if message.bias_loadings is not None:
        w.f64(message.bias_loadings[rows])


def _encode_map_share(message: MapShare, w: _Writer) -> None:
    entries = message.landmarks
    n = len(entries)
    w.string(message.sender, "sender")
    w.f64([message.stamp, message.odometry.x, message.odometry.y, message.odometry.theta])
    odom = np.asarray(message.odometry_covariance).reshape(1, 3, 3)
    covariances = np.array([e.covariance for e in entries]).reshape(n, 2, 2)
    with_obs = [e for e in entries if e.observation is not None]
    for e in entries:
        if e.observation is None and e.observation_covariance is not None:
            raise WireFormatError(
                f"MapShare from {message.sender}: landmark {e.id!r} has an observation covariance but no observation"
            )
    observations = np.array([e.observation for e in with_obs]).reshape(len(with_obs), 2)
    obs_covariances = np.array([e.observation_covariance for e in with_obs]).reshape(len(with_obs), 2, 2)
    odom_full = not _symmetric(odom)
    cov_full = not _symmetric(covariances)
    obs_full = not _symmetric(obs_covariances)
    w.u8((_MS_ODOM_FULL if odom_full else 0) | (_MS_COV_FULL if cov_full else 0) | (_MS_OBS_FULL if obs_full else 0))
    w.f64(_pack_matrices(odom, odom_full))
    w.u32(n)
    ids = [e.id for e in entries]
    _check_count(n, f"MapShare from {message.sender}", "landmark ids")
    if len(set(ids)) != n:
        raise WireFormatError(f"MapShare from {message.sender}: duplicate landmark ids")
    w.ids(ids, "landmark ids")
    w.bits([e.observation is not None for e in entries])
    w.bits([e.observation_stamp is not None for e in entries])
    w.f64(np.array([e.position for e in entries]).reshape(n, 2))
    w.f64(_pack_matrices(covariances, cov_full))
    w.f64([e.last_seen for e in entries])
    w.varints([e.recency for e in entries])
    w.varints([e.observation_count for e in entries])
    w.f64(observations)
    w.f64(_pack_matrices(obs_covariances, obs_full))
    w.f64([e.observation_stamp for e in entries if e.observation_stamp is not None])


def encode_message(message) -> bytes:
    """The wire bytes of a :class:`TrackExchange`, :class:`MapShare` or :class:`Hello`.

    Raises:
        TypeError: ``message`` is not one of these.
        WireFormatError: it cannot be encoded (an empty or over-long name or id, duplicate ids).
    """
    w = _Writer()
    if isinstance(message, TrackExchange):
        kind = TYPE_TRACK_EXCHANGE
        _encode_track_exchange(message, w)
    elif isinstance(message, MapShare):
        kind = TYPE_MAP_SHARE
        _encode_map_share(message, w)
    elif isinstance(message, Hello):
        kind = TYPE_HELLO
        w.string(message.sender, "sender")
        w.f64([message.stamp])
    else:
        raise TypeError(f"cannot encode a {type(message).__name__}; expected TrackExchange, MapShare or Hello")
    body = w.getvalue()
    return _HEADER.pack(MAGIC, WIRE_VERSION, kind, len(body)) + body


# ---------------------------------------------------------------------------------------------- decoding


class _Reader:
    def __init__(self, data: bytes, offset: int, kind: str, version: int = WIRE_VERSION):
        self.data = data
        self.offset = offset
        self.kind = kind
        self.version = version

    def error(self, text: str) -> WireFormatError:
        return WireFormatError(f"{self.kind}: {text}")

    def take(self, count: int, what: str) -> bytes:
        end = self.offset + count
        if count < 0 or end > len(self.data):
            left = len(self.data) - self.offset
            raise self.error(f"truncated at byte {self.offset} reading {what} (need {count} bytes, {left} left)")
        chunk = self.data[self.offset : end]
        self.offset = end
        return chunk

    def u8(self, what: str) -> int:
        return self.take(1, what)[0]

    def u32(self, what: str) -> int:
        return struct.unpack("<I", self.take(4, what))[0]

    def f64(self, count: int, what: str, *, finite: bool = True) -> np.ndarray:
        values = np.frombuffer(self.take(8 * count, what), dtype="<f8").astype(np.float64)
        if finite and not np.all(np.isfinite(values)):
            bad = int(np.flatnonzero(~np.isfinite(values))[0])
            raise self.error(f"non-finite number {values[bad]} in {what} (element {bad})")
        return values

    def string(self, what: str) -> str:
        length = self.u8(f"{what} length")
        if length == 0:
            raise self.error(f"{what} is empty")
        return self._utf8(self.take(length, what), what)

    def _utf8(self, data: bytes, what: str) -> str:
        try:
            return data.decode("utf-8")
        except UnicodeDecodeError as error:
            raise self.error(f"{what} is not valid UTF-8 ({error.reason} at byte {error.start})") from None

    def ids(self, count: int, what: str) -> tuple[str, ...]:
        # linear: each id is checked against a set of those before it as it is read (a list scan per id was
        # quadratic, 46 s for 40,000 ids on the transport's callback thread)
        if count > MAX_IDS:
            raise self.error(f"{count} {what}: a message carries at most {MAX_IDS}")
        out = []
        seen: set[bytes] = set()
        previous = b""
        for index in range(count):
            shared, length = struct.unpack("<BB", self.take(2, f"{what}[{index}] prefix"))
            if shared > len(previous):
                raise self.error(f"{what}[{index}] shares {shared} bytes with a {len(previous)}-byte previous id")
            data = previous[:shared] + self.take(length, f"{what}[{index}]")
            if not data:
                raise self.error(f"{what}[{index}] is empty")
            text = self._utf8(data, f"{what}[{index}]")
            if data in seen:
                raise self.error(f"duplicate id {text!r} in {what} (at [{index}])")
            seen.add(data)
            out.append(text)
            previous = data
        return tuple(out)

    def bits(self, count: int, what: str) -> np.ndarray:
        packed = np.frombuffer(self.take((count + 7) // 8, what), dtype=np.uint8)
        flags = np.unpackbits(packed, bitorder="little")
        if flags[count:].any():
            raise self.error(f"padding bits of {what} are not zero")
        return flags[:count].astype(bool)

    def varints(self, count: int, what: str) -> np.ndarray:
        out = np.empty(count, dtype=np.int64)
        data = self.data
        for index in range(count):
            value = 0
            shift = 0
            while True:
                if self.offset >= len(data):
                    raise self.error(f"truncated at byte {self.offset} reading {what}[{index}]")
                byte = data[self.offset]
                self.offset += 1
                value |= (byte & 0x7F) << shift
                if not byte & 0x80:
                    break
                shift += 7
                if shift > 63:
                    raise self.error(f"varint {what}[{index}] is longer than 10 bytes")
            if value >= 2**64:
                raise self.error(f"varint {what}[{index}] overflows 64 bits")
            out[index] = (value >> 1) ^ -(value & 1)
        return out

    def matrices(self, count: int, k: int, full: bool, what: str, *, finite: bool = True) -> np.ndarray:
        size = k * k if full else k * (k + 1) // 2
        return _unpack_matrices(self.f64(count * size, what, finite=finite), count, k, full)

    def flags(self, allowed: int) -> int:
        value = self.u8("flags")
        if value & ~allowed:
            raise self.error(f"unknown flag bits 0x{value & ~allowed:02x}")
        return value

    def finish(self) -> None:
        if self.offset != len(self.data):
            raise self.error(f"{len(self.data) - self.offset} trailing bytes after the message")


def _decode_track_exchange(r: _Reader) -> TrackExchange:
    # One function on purpose: it reads the binary layout field by field in the order the module docstring
    # gives it, so that the two can be compared line by line.
    sender = r.string("sender")
    receiver = r.string("receiver")
    stamp = float(r.f64(1, "stamp")[0])
    n = r.u32("track count")
    flags = r.flags(_TX_FLAGS[r.version])
    odometry = None
    if flags & _TX_ODOMETRY:
        x, y, theta = r.f64(3, "odometry")
        odometry = Pose(float(x), float(y), float(theta))
    # every track takes at least 2 (id) + 8 * (4 + 10) bytes: refuse impossible counts before allocating
    if n * 114 > len(r.data) - r.offset:
        raise r.error(f"track count {n} does not fit in the {len(r.data) - r.offset} bytes left")
    ids = r.ids(n, "ids")
    observed = r.bits(n, "observed")
    confirmed = r.bits(n, "confirmed")
    hits = r.varints(n, "hits")
    staleness = r.varints(n, "staleness")
    coupled = r.bits(n, "coupled") if flags & _TX_COUPLED else None
    states = r.f64(n * 4, "states").reshape(n, 4)
    covariances = r.matrices(n, 4, bool(flags & _TX_COV_FULL), "covariances")
    all_rows = bool(flags & _TX_ALL_ROWS)
    m = n if all_rows else int(observed.sum())
    info_vectors_m = r.f64(m * 2, "info_vectors").reshape(m, 2)
    info_matrices_m = r.matrices(m, 2, bool(flags & _TX_INFO_FULL), "info_matrices")
    measurements_m = r.f64(m * 2, "measurements", finite=not all_rows).reshape(m, 2)
    measurement_covariances_m = r.matrices(m, 2, bool(flags & _TX_MCOV_FULL), "measurement_covariances")
    bias_loadings_m = r.f64(m * 6, "bias_loadings").reshape(m, 2, 3) if flags & _TX_BIAS else None
    r.finish()
    if all_rows:
        bad = ~np.isfinite(measurements_m).all(axis=1) & observed
        if bad.any():
            raise r.error(f"non-finite measurement of observed track {ids[int(np.flatnonzero(bad)[0])]!r}")
        info_vectors, info_matrices = info_vectors_m, info_matrices_m
        measurements, measurement_covariances = measurements_m, measurement_covariances_m
        bias_loadings = bias_loadings_m
    else:
        info_vectors = np.zeros((n, 2))
        info_matrices = np.zeros((n, 2, 2))
        measurements = np.full((n, 2), np.nan)
        measurement_covariances = np.zeros((n, 2, 2))
        info_vectors[observed] = info_vectors_m
        info_matrices[observed] = info_matrices_m
        measurements[observed] = measurements_m
        measurement_covariances[observed] = measurement_covariances_m
        bias_loadings = None
        if bias_loadings_m is not None:
            bias_loadings = np.zeros((n, 2, 3))
            bias_loadings[observed] = bias_loadings_m
    return TrackExchange(
        sender=sender,
        receiver=receiver,
        stamp=stamp,
        ids=ids,
        states=states,
        covariances=covariances,
        observed=observed,
        info_vectors=info_vectors,
        info_matrices=info_matrices,
        measurements=measurements,
        measurement_covariances=measurement_covariances,
        confirmed=confirmed,
        hits=hits,
        staleness=staleness,
        odometry=odometry,
        coupled=coupled,
        bias_loadings=bias_loadings,
    )


def _decode_map_share(r: _Reader) -> MapShare:
    sender = r.string("sender")
    head = r.f64(4, "stamp and odometry")
    flags = r.flags(_MS_FLAGS)
    odometry_covariance = r.matrices(1, 3, bool(flags & _MS_ODOM_FULL), "odometry_covariance")[0]
    n = r.u32("landmark count")
    # every landmark takes at least 2 (id) + 8 * (2 + 3 + 1) + 2 (varints) bytes
    if n * 52 > len(r.data) - r.offset:
        raise r.error(f"landmark count {n} does not fit in the {len(r.data) - r.offset} bytes left")
    ids = r.ids(n, "landmark ids")
    has_observation = r.bits(n, "has_observation")
    has_stamp = r.bits(n, "has_observation_stamp")
    positions = r.f64(n * 2, "positions").reshape(n, 2)
    covariances = r.matrices(n, 2, bool(flags & _MS_COV_FULL), "covariances")
    last_seen = r.f64(n, "last_seen")
    recency = r.varints(n, "recency")
    counts = r.varints(n, "observation_count")
    k = int(has_observation.sum())
    observations = r.f64(k * 2, "observations").reshape(k, 2)
    obs_covariances = r.matrices(k, 2, bool(flags & _MS_OBS_FULL), "observation_covariances")
    stamps = r.f64(int(has_stamp.sum()), "observation_stamps")
    r.finish()
    entries = []
    next_obs = iter(range(k))
    next_stamp = iter(stamps.tolist())
    for i in range(n):
        obs = next(next_obs) if has_observation[i] else None
        entries.append(
            LandmarkEntry(
                id=ids[i],
                position=positions[i],
                covariance=covariances[i],
                last_seen=float(last_seen[i]),
                recency=int(recency[i]),
                observation=None if obs is None else observations[obs],
                observation_covariance=None if obs is None else obs_covariances[obs],
                observation_count=int(counts[i]),
                observation_stamp=next(next_stamp) if has_stamp[i] else None,
            )
        )
    odometry = Pose(float(head[1]), float(head[2]), float(head[3]))
    return MapShare(sender, float(head[0]), tuple(entries), odometry, odometry_covariance)


def _decode_hello(r: _Reader) -> Hello:
    sender = r.string("sender")
    stamp = float(r.f64(1, "stamp")[0])
    r.finish()
    return Hello(sender, stamp)


_DECODERS = {TYPE_TRACK_EXCHANGE: _decode_track_exchange, TYPE_MAP_SHARE: _decode_map_share, TYPE_HELLO: _decode_hello}


def peek_header(data: bytes) -> tuple[int, int, int]:
    """``(version, type code, body length)`` of a payload, after checking the magic and the length field.

    Raises :class:`WireFormatError` for a short payload, a wrong magic or a length that disagrees with the
    payload; it does not check the version or the type (see :func:`decode_message`).
    """
    data = bytes(data)
    if len(data) < HEADER_SIZE:
        raise WireFormatError(f"payload of {len(data)} bytes is shorter than the {HEADER_SIZE}-byte header")
    magic, version, kind, length = _HEADER.unpack_from(data)
    if magic != MAGIC:
        raise WireFormatError(f"bad magic {magic!r} (expected {MAGIC!r}): not a motlee_graph wire message")
    if length != len(data) - HEADER_SIZE:
        raise WireFormatError(f"header says {length} body bytes, payload has {len(data) - HEADER_SIZE}")
    return version, kind, length


def decode_message(data: bytes | bytearray | memoryview) -> TrackExchange | MapShare | Hello:
    """The message encoded in ``data``; raises :class:`WireFormatError` saying what is wrong with it."""
    data = bytes(data)
    version, kind, _ = peek_header(data)
    if version not in SUPPORTED_VERSIONS:
        raise WireFormatError(
            f"unsupported wire format version {version} (this build reads {sorted(SUPPORTED_VERSIONS)})"
        )
    decoder = _DECODERS.get(kind)
    if decoder is None:
        raise WireFormatError(f"unknown message type {kind} (known: {MESSAGE_TYPES})")
    return decoder(_Reader(data, HEADER_SIZE, MESSAGE_TYPES[kind], version))
