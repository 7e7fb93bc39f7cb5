"""Wire format: exact round trips, rejection of every kind of malformed input, message sizes."""

from __future__ import annotations

import dataclasses
import struct

import numpy as np
import pytest

from motlee_graph.io.messages import Pose
from motlee_graph.transport import wire
from motlee_graph.transport.messages import Hello, LandmarkEntry, MapShare, TrackExchange
from motlee_graph.transport.wire import WireFormatError, decode_message, encode_message

HEADER = struct.Struct("<2sBBI")


def spd(rng, n: int, k: int) -> np.ndarray:
    a = rng.normal(size=(n, k, k))
    m = a @ np.swapaxes(a, 1, 2) + 0.1 * np.eye(k)
    return 0.5 * (m + np.swapaxes(m, 1, 2))


def track_exchange(rng, n: int = 6, observed=None, sender: str = "r0", receiver: str = "r1") -> TrackExchange:
    """A typical exchange: rows that were not measured hold the canonical zero/NaN values."""
    observed = rng.random(n) < 0.4 if observed is None else np.asarray(observed, dtype=bool)
    info_matrices = np.zeros((n, 2, 2))
    info_vectors = np.zeros((n, 2))
    measurements = np.full((n, 2), np.nan)
    measurement_covariances = np.zeros((n, 2, 2))
    m = int(observed.sum())
    info_matrices[observed] = spd(rng, m, 2)
    info_vectors[observed] = rng.normal(size=(m, 2))
    measurements[observed] = rng.normal(size=(m, 2)) * 5
    measurement_covariances[observed] = spd(rng, m, 2)
    return TrackExchange(
        sender=sender,
        receiver=receiver,
        stamp=1_700_000_000.0 + rng.random(),
        ids=tuple(f"{sender}.{10 + 3 * i}" for i in range(n)),
        states=rng.normal(size=(n, 4)) * 3,
        covariances=spd(rng, n, 4),
        observed=observed,
        info_vectors=info_vectors,
        info_matrices=info_matrices,
        measurements=measurements,
        measurement_covariances=measurement_covariances,
        confirmed=rng.random(n) < 0.5,
        hits=rng.integers(0, 400, n),
        staleness=rng.integers(0, 40, n),
    )


def map_share(rng, n: int = 5) -> MapShare:
    entries = []
    for i in range(n):
        observed = i % 2 == 0
        entries.append(
            LandmarkEntry(
                id=f"r2.c{i}",
                position=rng.normal(size=2) * 4,
                covariance=spd(rng, 1, 2)[0],
                last_seen=1_700_000_000.0 + rng.random(),
                recency=int(rng.integers(1, 30)),
                observation=rng.normal(size=2) if observed else None,
                observation_covariance=spd(rng, 1, 2)[0] if observed else None,
                observation_count=int(rng.integers(1, 9)) if observed else 0,
                observation_stamp=1_700_000_000.5 if i % 4 == 0 else None,
            )
        )
    return MapShare("r2", 1_700_000_001.25, tuple(entries), Pose(1.5, -2.25, 0.3), spd(rng, 1, 3)[0])


def assert_identical(a, b) -> None:
    """Same type and every field equal bit for bit (arrays: dtype, shape and bytes; NaNs included)."""
    assert type(a) is type(b)
    for f in dataclasses.fields(a):
        x, y = getattr(a, f.name), getattr(b, f.name)
        if isinstance(x, np.ndarray):
            assert x.dtype == y.dtype and x.shape == y.shape, f.name
            assert x.tobytes() == y.tobytes(), f.name
        elif dataclasses.is_dataclass(x) and not isinstance(x, Pose):
            assert_identical(x, y)
        elif isinstance(x, tuple) and x and dataclasses.is_dataclass(x[0]):
            assert len(x) == len(y), f.name
            for p, q in zip(x, y, strict=True):
                assert_identical(p, q)
        else:
            assert x == y, f.name
            if isinstance(x, float):
                assert struct.pack("<d", x) == struct.pack("<d", y), f.name


def reheader(body: bytes, kind: int, version: int = 1, magic: bytes = b"MG", length: int | None = None) -> bytes:
    return HEADER.pack(magic, version, kind, len(body) if length is None else length) + body


# ------------------------------------------------------------------------------------------ round trips


@pytest.mark.parametrize("n", [0, 1, 7, 40])
def test_track_exchange_round_trip_is_exact(n):
    rng = np.random.default_rng(n)
    message = track_exchange(rng, n)
    payload = encode_message(message)
    assert payload[:2] == b"MG" and payload[2] == wire.WIRE_VERSION and payload[3] == 1
    assert_identical(message, decode_message(payload))


def test_track_exchange_with_the_senders_odometry_round_trips():
    message = dataclasses.replace(track_exchange(np.random.default_rng(3), 4), odometry=Pose(1.25, -3.5, 0.1))
    payload = encode_message(message)
    decoded = decode_message(payload)
    assert decoded.odometry == Pose(1.25, -3.5, 0.1)
    assert_identical(message, decoded)
    assert len(payload) == len(encode_message(dataclasses.replace(message, odometry=None))) + 24


def test_track_exchange_with_uncoupled_rows_round_trips():
    message = dataclasses.replace(track_exchange(np.random.default_rng(4), 9), coupled=[True, False] * 4 + [True])
    decoded = decode_message(encode_message(message))
    assert decoded.coupled.tolist() == [True, False] * 4 + [True]
    assert_identical(message, decoded)
    all_coupled = dataclasses.replace(message, coupled=[True] * 9)
    assert all_coupled.coupled is None  # "all coupled" is stored as None and costs nothing on the wire


def test_track_exchange_all_observed_and_none_observed():
    rng = np.random.default_rng(1)
    for observed in ([True] * 5, [False] * 5):
        message = track_exchange(rng, 5, observed=observed)
        assert_identical(message, decode_message(encode_message(message)))


def test_asymmetric_matrices_are_sent_in_full():
    rng = np.random.default_rng(2)
    message = track_exchange(rng, 4, observed=[True, False, True, True])
    covariances = np.array(message.covariances)
    covariances[1, 0, 3] += 1e-15  # not bitwise symmetric any more
    asym = dataclasses.replace(message, covariances=covariances)
    payload = encode_message(asym)
    assert len(payload) == len(encode_message(message)) + 4 * 6 * 8
    assert_identical(asym, decode_message(payload))


def test_non_canonical_unobserved_rows_are_sent():
    rng = np.random.default_rng(3)
    message = track_exchange(rng, 4, observed=[True, False, False, True])
    measurements = np.array(message.measurements)
    measurements[1] = [0.5, -0.0]
    odd = dataclasses.replace(message, measurements=measurements)
    assert_identical(odd, decode_message(encode_message(odd)))


def test_extreme_integers_and_odd_ids_round_trip():
    rng = np.random.default_rng(4)
    message = track_exchange(rng, 3)
    big = np.iinfo(np.int64)
    odd = dataclasses.replace(
        message,
        ids=("r0~2.1", "ü-ß.2", "r0~2.10"),
        hits=[big.max, big.min, -1],
        staleness=[0, big.max // 4, 127],
    )
    assert_identical(odd, decode_message(encode_message(odd)))


def test_map_share_round_trip_is_exact():
    rng = np.random.default_rng(5)
    for n in (0, 1, 6):
        message = map_share(rng, n)
        assert_identical(message, decode_message(encode_message(message)))


def test_hello_round_trip_is_exact():
    message = Hello("r1", 1_700_000_000.123456789)
    payload = encode_message(message)
    assert len(payload) == 8 + 1 + 2 + 8
    assert decode_message(payload) == message


def test_decode_accepts_bytearray_and_memoryview():
    payload = encode_message(Hello("r1", 2.5))
    assert decode_message(bytearray(payload)) == decode_message(memoryview(payload)) == Hello("r1", 2.5)


def test_encode_refuses_what_it_cannot_carry():
    rng = np.random.default_rng(6)
    with pytest.raises(TypeError, match="cannot encode a str"):
        encode_message("hello")
    with pytest.raises(WireFormatError, match="sender must be a non-empty string"):
        encode_message(Hello("", 1.0))
    with pytest.raises(WireFormatError, match="at most 255"):
        encode_message(Hello("r" * 256, 1.0))
    message = track_exchange(rng, 2)
    with pytest.raises(WireFormatError, match="duplicate track ids"):
        encode_message(dataclasses.replace(message, ids=("a", "a")))


# ------------------------------------------------------------------------------------------ rejection


def test_short_payload_and_bad_magic():
    with pytest.raises(WireFormatError, match="shorter than the 8-byte header"):
        decode_message(b"MG\x01")
    with pytest.raises(WireFormatError, match="bad magic"):
        decode_message(reheader(b"\x02r1" + struct.pack("<d", 1.0), 3, magic=b"XX"))
    with pytest.raises(WireFormatError, match="bad magic"):
        decode_message(b'{"sender": "r0"}')


def test_wrong_version_is_rejected():
    payload = bytearray(encode_message(Hello("r1", 1.0)))
    payload[2] = 3
    with pytest.raises(WireFormatError, match="unsupported wire format version 3"):
        decode_message(bytes(payload))
    payload[2] = 0
    with pytest.raises(WireFormatError, match="unsupported wire format version 0"):
        decode_message(bytes(payload))


def test_unknown_type_is_rejected():
    payload = bytearray(encode_message(Hello("r1", 1.0)))
    payload[3] = 9
    with pytest.raises(WireFormatError, match="unknown message type 9"):
        decode_message(bytes(payload))


def test_length_field_must_match():
    payload = encode_message(Hello("r1", 1.0))
    with pytest.raises(WireFormatError, match="header says 11 body bytes, payload has 10"):
        decode_message(payload[:-1])
    with pytest.raises(WireFormatError, match="header says 11 body bytes, payload has 12"):
        decode_message(payload + b"\x00")


@pytest.mark.parametrize("kind", ["exchange", "map", "hello"])
def test_every_truncation_and_every_extension_is_rejected(kind):
    rng = np.random.default_rng(7)
    message = {"exchange": track_exchange(rng, 5), "map": map_share(rng, 4), "hello": Hello("r1", 1.0)}[kind]
    payload = encode_message(message)
    code, body = payload[3], payload[8:]
    for cut in range(len(body)):
        with pytest.raises(WireFormatError):
            decode_message(reheader(body[:cut], code))
    with pytest.raises(WireFormatError, match="1 trailing bytes"):
        decode_message(reheader(body + b"\x00", code))


def test_random_corruption_never_escapes_as_another_error():
    """Flipped bytes either still decode to a message or raise WireFormatError: nothing else."""
    rng = np.random.default_rng(8)
    payloads = [encode_message(track_exchange(rng, 6)), encode_message(map_share(rng, 5))]
    for payload in payloads:
        for _ in range(400):
            corrupt = bytearray(payload)
            for index in rng.integers(8, len(payload), size=int(rng.integers(1, 4))):
                corrupt[index] = int(rng.integers(0, 256))
            try:
                decode_message(bytes(corrupt))
            except WireFormatError:
                pass


def hello_body(sender: bytes, stamp: float) -> bytes:
    return bytes([len(sender)]) + sender + struct.pack("<d", stamp)


def test_non_finite_numbers_are_rejected():
    for value in (float("nan"), float("inf"), -float("inf")):
        with pytest.raises(WireFormatError, match=r"non-finite number .* in stamp"):
            decode_message(reheader(hello_body(b"r1", value), 3))
    rng = np.random.default_rng(9)
    message = track_exchange(rng, 3, observed=[True, False, True])
    states = np.array(message.states)
    states[2, 1] = np.inf
    # the encoder does not validate numbers; the decoder does
    with pytest.raises(WireFormatError, match=r"non-finite number inf in states \(element 9\)"):
        decode_message(encode_message(dataclasses.replace(message, states=states)))
    measurements = np.array(message.measurements)
    measurements[0, 0] = np.nan  # an observed row
    with pytest.raises(WireFormatError, match="non-finite number nan in measurements"):
        decode_message(encode_message(dataclasses.replace(message, measurements=measurements)))


def test_non_finite_measurement_of_observed_row_rejected_when_all_rows_are_sent():
    rng = np.random.default_rng(10)
    message = track_exchange(rng, 3, observed=[True, False, True])
    measurements = np.array(message.measurements)
    measurements[1] = [1.0, 2.0]  # not canonical: every row is sent
    measurements[2] = [np.nan, 1.0]
    with pytest.raises(WireFormatError, match=r"non-finite measurement of observed track 'r0\.16'"):
        decode_message(encode_message(dataclasses.replace(message, measurements=measurements)))


def test_names_must_be_utf8_and_non_empty():
    with pytest.raises(WireFormatError, match="sender is not valid UTF-8"):
        decode_message(reheader(hello_body(b"r\xff", 1.0), 3))
    with pytest.raises(WireFormatError, match="sender is empty"):
        decode_message(reheader(hello_body(b"", 1.0), 3))


def exchange_body(ids_block: bytes, n: int, flags: int = 0, bits: bytes | None = None) -> bytes:
    """A TrackExchange body with ``n`` unobserved tracks and the given raw id block."""
    nbytes = (n + 7) // 8
    bits = bytes(nbytes) if bits is None else bits
    body = b"\x02r0" + b"\x02r1" + struct.pack("<d", 1.0) + struct.pack("<IB", n, flags)  # count at byte 14
    body += ids_block + bits + bytes(nbytes) + bytes(n) + bytes(n)
    body += np.zeros(n * 4).tobytes() + np.tile(np.eye(4)[np.triu_indices(4)], n).tobytes()
    return body


def test_hand_built_exchange_decodes():
    message = decode_message(reheader(exchange_body(b"\x00\x01a\x00\x01b", 2), 1))
    assert message.ids == ("a", "b") and message.sender == "r0" and message.receiver == "r1"
    assert np.array_equal(message.covariances, np.stack([np.eye(4)] * 2))
    assert np.isnan(message.measurements).all() and not message.observed.any()


def test_bad_ids_are_rejected():
    with pytest.raises(WireFormatError, match="duplicate id 'a' in ids"):
        decode_message(reheader(exchange_body(b"\x00\x01a\x00\x01a", 2), 1))
    with pytest.raises(WireFormatError, match=r"ids\[1\] shares 3 bytes with a 1-byte previous id"):
        decode_message(reheader(exchange_body(b"\x00\x01a\x03\x01b", 2), 1))
    with pytest.raises(WireFormatError, match=r"ids\[0\] is empty"):
        decode_message(reheader(exchange_body(b"\x00\x00\x00\x01b", 2), 1))
    with pytest.raises(WireFormatError, match=r"ids\[1\] is not valid UTF-8"):
        decode_message(reheader(exchange_body(b"\x00\x02\xc3\xa9\x01\x01\xff", 2), 1))


def test_bad_flags_padding_and_counts_are_rejected():
    with pytest.raises(WireFormatError, match="unknown flag bits 0x40"):
        decode_message(reheader(exchange_body(b"\x00\x01a", 1, flags=0x40), 1))
    with pytest.raises(WireFormatError, match="unknown flag bits 0x80"):
        decode_message(reheader(exchange_body(b"\x00\x01a", 1, flags=0x80), 1, version=2))
    with pytest.raises(WireFormatError, match="padding bits of observed are not zero"):
        decode_message(reheader(exchange_body(b"\x00\x01a", 1, bits=b"\x02"), 1))
    body = exchange_body(b"\x00\x01a", 1)
    huge = body[:14] + struct.pack("<I", 10**9) + body[18:]
    with pytest.raises(WireFormatError, match="track count 1000000000 does not fit"):
        decode_message(reheader(huge, 1))


def test_varint_overflow_is_rejected():
    body = bytearray(exchange_body(b"\x00\x01a", 1))
    hits_at = 14 + 5 + 3 + 2  # names and stamp, count and flags, the id, two bit bytes
    assert body[hits_at] == 0
    body[hits_at : hits_at + 1] = b"\xff" * 11
    with pytest.raises(WireFormatError, match=r"varint hits\[0\] is longer than 10 bytes"):
        decode_message(reheader(bytes(body), 1))


def test_map_share_with_bad_landmark_count_is_rejected():
    rng = np.random.default_rng(11)
    payload = bytearray(encode_message(map_share(rng, 2)))
    count_at = 8 + 3 + 32 + 1 + 6 * 8
    assert struct.unpack_from("<I", payload, count_at)[0] == 2
    struct.pack_into("<I", payload, count_at, 3)
    with pytest.raises(WireFormatError, match=r"^MapShare: "):
        decode_message(bytes(payload))


def test_peek_header():
    payload = encode_message(Hello("r1", 1.0))
    assert wire.peek_header(payload) == (wire.WIRE_VERSION, 3, len(payload) - 8)


def with_bias_loadings(rng, exchange: TrackExchange) -> TrackExchange:
    loadings = np.zeros((len(exchange), 2, 3))
    loadings[exchange.observed] = rng.normal(size=(int(exchange.observed.sum()), 2, 3)) * 0.1
    return dataclasses.replace(exchange, bias_loadings=loadings)


def test_bias_loadings_round_trip_exactly_and_cost_six_floats_per_measured_row():
    rng = np.random.default_rng(31)
    plain = track_exchange(rng, 9, observed=[True, False, True, True, False, False, True, False, True])
    biased = with_bias_loadings(rng, plain)
    decoded = decode_message(encode_message(biased))
    assert_identical(biased, decoded)
    assert decoded.bias_loadings[~biased.observed].tobytes() == np.zeros((4, 2, 3)).tobytes()
    assert len(encode_message(biased)) - len(encode_message(plain)) == 5 * 6 * 8
    assert decode_message(encode_message(plain)).bias_loadings is None


def test_bias_loadings_of_an_unmeasured_row_send_every_row():
    """A non-zero loading on an unmeasured row is not canonical: every row travels, nothing is lost."""
    rng = np.random.default_rng(32)
    exchange = with_bias_loadings(rng, track_exchange(rng, 4, observed=[True, False, False, True]))
    loadings = np.array(exchange.bias_loadings)
    loadings[1] = 0.5
    exchange = dataclasses.replace(exchange, bias_loadings=loadings)
    assert_identical(exchange, decode_message(encode_message(exchange)))


def test_version_1_exchanges_still_decode_and_cannot_carry_bias_loadings():
    rng = np.random.default_rng(33)
    plain = track_exchange(rng, 5)
    body = encode_message(plain)[wire.HEADER_SIZE :]
    assert_identical(plain, decode_message(reheader(body, 1, version=1)))
    biased = encode_message(with_bias_loadings(rng, plain))[wire.HEADER_SIZE :]
    with pytest.raises(WireFormatError, match="unknown flag bits 0x40"):
        decode_message(reheader(biased, 1, version=1))
    assert decode_message(reheader(biased, 1, version=2)).bias_loadings is not None


# ------------------------------------------------------------------------------------------ sizes


def test_typical_message_sizes_are_compact():
    """A 10-track exchange with 3 measured tracks: 8 header, 27 names/stamp/count/flags, 2 x 2 bytes of bits,
    per track at most 4 bytes of id (front-coded), 3 bytes of varints, 32 state and 80 covariance, per
    measured track 16 + 24 + 16 + 24."""
    rng = np.random.default_rng(12)
    exchange = track_exchange(rng, 10, observed=[True, False, True, False, False, True, False, False, False, False])
    size = len(encode_message(exchange))
    floats = 10 * (32 + 80) + 3 * 80
    assert floats < size <= 8 + 27 + 4 + (2 + 5) + 9 * 4 + 10 * 3 + floats
    assert size < 1500
    share = map_share(rng, 12)
    assert len(encode_message(share)) < 12 * 110


@pytest.mark.parametrize(
    ("field_name", "bad_value"),
    [
        ("bias_loadings", np.zeros((3, 2, 2))),
        ("covariances", np.zeros((3, 4))),
        ("measurements", [[1.0, 2.0]] * 3 + [["a", "b"]]),
        ("hits", np.zeros(2, dtype=np.int64)),
        ("coupled", np.ones(4, dtype=bool)),
    ],
)
def test_a_wrongly_shaped_hand_built_exchange_names_the_field_and_the_message(field_name, bad_value):
    exchange = track_exchange(np.random.default_rng(33), 3, observed=[True, False, True])
    with pytest.raises(ValueError, match=rf"TrackExchange r0->r1 at stamp .*: {field_name}: expected"):
        dataclasses.replace(exchange, **{field_name: bad_value})


def test_a_row_array_that_does_not_convert_names_the_field():
    exchange = track_exchange(np.random.default_rng(34), 3, observed=[True, False, True])
    with pytest.raises(ValueError, match=r"TrackExchange r0->r1 at stamp .*: hits: expected 3 values of type int64"):
        dataclasses.replace(exchange, hits=["a", "b", "c"])


def _id_block(ids) -> bytes:
    """An id list without front-coding: each id sent whole."""
    return b"".join(bytes([0, len(i)]) + i for i in ids)


def test_duplicate_id_check_is_linear_and_names_where():
    """The duplicate found last (worst case of the old list scan: 46 s for 40,000 ids) is found in one pass."""
    import time

    n = wire.MAX_IDS
    ids = [f"i{k}".encode() for k in range(n - 1)] + [f"i{n - 2}".encode()]
    payload = reheader(exchange_body(_id_block(ids), n), 1)
    tic = time.perf_counter()
    with pytest.raises(WireFormatError, match=rf"duplicate id 'i{n - 2}' in ids \(at \[{n - 1}\]\)"):
        decode_message(payload)
    assert time.perf_counter() - tic < 1.0  # the old check took 3.2 s here


def test_ids_per_message_are_limited_with_a_clear_error():
    n = wire.MAX_IDS + 1
    ids = [f"i{k}".encode() for k in range(n)]
    with pytest.raises(WireFormatError, match=rf"TrackExchange: {n} ids: a message carries at most {wire.MAX_IDS}"):
        decode_message(reheader(exchange_body(_id_block(ids), n), 1))
    big = track_exchange(np.random.default_rng(1), n, observed=np.zeros(n, bool))
    with pytest.raises(WireFormatError, match=rf"TrackExchange from r0: {n} track ids; a message carries at most"):
        encode_message(big)
    at_limit = track_exchange(np.random.default_rng(2), wire.MAX_IDS, observed=np.zeros(wire.MAX_IDS, bool))
    assert decode_message(encode_message(at_limit)).ids == at_limit.ids
    landmarks = dataclasses.replace(
        map_share(np.random.default_rng(3), 1),
        landmarks=tuple(LandmarkEntry(f"l{k}", np.zeros(2), np.eye(2), 1.0, 1) for k in range(wire.MAX_IDS + 1)),
    )
    with pytest.raises(WireFormatError, match="MapShare from r2: 10001 landmark ids; a message carries at most"):
        encode_message(landmarks)
