"""Property-based tests of the wire decoder (hypothesis, derandomized): whatever bytes a peer sends, decoding
gives a message or raises WireFormatError, nothing else; generated messages round-trip bit for bit."""

from __future__ import annotations

import numpy as np
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from test_transport_wire import assert_identical, map_share, track_exchange

from motlee_graph.transport.messages import Hello
from motlee_graph.transport.wire import MAX_IDS, WireFormatError, decode_message, encode_message

QUICK = settings(max_examples=150, derandomize=True, deadline=None, suppress_health_check=[HealthCheck.too_slow])


def decodes_or_says_why(payload: bytes) -> None:
    try:
        decode_message(payload)
    except WireFormatError as error:
        assert str(error)  # says what is wrong


@st.composite
def messages(draw):
    rng = np.random.default_rng(draw(st.integers(0, 2**32 - 1)))
    kind = draw(st.sampled_from(["tracks", "map", "hello"]))
    if kind == "tracks":
        return track_exchange(rng, draw(st.integers(0, 12)))
    if kind == "map":
        return map_share(rng, draw(st.integers(0, 8)))
    return Hello(draw(st.text(min_size=1, max_size=20)), draw(st.floats(allow_nan=False, allow_infinity=False)))


@QUICK
@given(st.binary(max_size=300))
def test_random_bytes_never_raise_anything_but_wire_format_errors(payload):
    decodes_or_says_why(payload)
    decodes_or_says_why(b"MG\x02" + payload)  # past the magic and version
    for kind in (1, 2, 3):
        decodes_or_says_why(b"MG\x02" + bytes([kind]) + len(payload).to_bytes(4, "little") + payload)


@settings(max_examples=50, derandomize=True, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(messages())
def test_generated_messages_round_trip_exactly(message):
    assert_identical(message, decode_message(encode_message(message)))


@QUICK
@given(messages(), st.data())
def test_corrupted_encodings_are_decoded_or_rejected_never_crash(message, data):
    payload = bytearray(encode_message(message))
    for _ in range(data.draw(st.integers(1, 4))):
        index = data.draw(st.integers(0, len(payload) - 1))
        action = data.draw(st.sampled_from(["flip", "set", "cut", "insert"]))
        if action == "flip":
            payload[index] ^= 1 << data.draw(st.integers(0, 7))
        elif action == "set":
            payload[index] = data.draw(st.integers(0, 255))
        elif action == "cut":
            del payload[index : index + data.draw(st.integers(1, 16))]
        else:
            payload[index:index] = data.draw(st.binary(min_size=1, max_size=16))
        if not payload:
            payload = bytearray(b"M")
    decodes_or_says_why(bytes(payload))


@settings(max_examples=20, derandomize=True, deadline=None)
@given(st.integers(MAX_IDS + 1, 2**32 - 1))
def test_any_id_count_above_the_limit_is_refused_before_allocating(count):
    body = b"\x02r0\x02r1" + np.float64(1.0).tobytes() + count.to_bytes(4, "little") + b"\x00"
    body += b"\x00" * (114 * MAX_IDS)  # room for MAX_IDS tracks, so the byte-count check alone lets small counts by
    payload = b"MG\x02\x01" + len(body).to_bytes(4, "little") + body
    try:
        decode_message(payload)
    except WireFormatError as error:
        assert "does not fit" in str(error) or f"at most {MAX_IDS}" in str(error)
    else:  # pragma: no cover - must not decode
        raise AssertionError("decoded an exchange with more ids than the limit")
