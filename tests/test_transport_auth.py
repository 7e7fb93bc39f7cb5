"""Authenticated messages: Ed25519 envelopes, the team's key files, and an authenticated Zenoh pair on loopback
that rejects unsigned, forged, misdirected and replayed messages without attributing them to anyone."""

from __future__ import annotations

import os
import stat

import pytest
from test_zenoh_transport import SCENARIO, T0, collect, wait_for

from motlee_graph.runtime.launcher import free_ports
from motlee_graph.transport.auth import (
    AuthError,
    Signer,
    Verifier,
    generate_keys,
    load_team_keys,
    private_key_path,
    public_key_path,
)
from motlee_graph.transport.messages import Hello
from motlee_graph.transport.wire import encode_message
from motlee_graph.transport.zenoh import ZenohSettings, ZenohTransport, message_key

KEY = "motlee/zt/r1/hello/r0"


@pytest.fixture(scope="module")
def keys(tmp_path_factory):
    """Key pairs of the scenario's robots, and of mallory (who is not in anyone's keyring)."""
    directory = tmp_path_factory.mktemp("keys") / "team"
    generate_keys(directory, ("r0", "r1", "r2"))
    generate_keys(directory.parent / "mallory", ("r0",))  # a key of her own, under r0's name
    return directory


def test_key_files_have_owner_only_private_keys(keys):
    assert stat.S_IMODE(keys.stat().st_mode) == 0o700
    for robot in ("r0", "r1", "r2"):
        assert stat.S_IMODE(private_key_path(keys, robot).stat().st_mode) == 0o600
        assert stat.S_IMODE(public_key_path(keys, robot).stat().st_mode) == 0o644
        assert private_key_path(keys, robot).read_bytes().startswith(b"-----BEGIN PRIVATE KEY-----")
    with pytest.raises(FileExistsError, match=r"r0\.key: a key file already exists"):
        generate_keys(keys, ("r0",))


def test_a_sealed_message_opens_once_and_only_where_it_was_sent(keys):
    signer = Signer(load_team_keys(keys, "r0", ()))
    verifier = Verifier(load_team_keys(keys, "r1", ("r0", "r2")))
    message = encode_message(Hello("r0", T0))
    sealed = signer.seal(KEY, message)
    assert len(sealed) - len(message) == 2 + 1 + 1 + 2 + 16 + 64
    assert verifier.open(KEY, "r0", sealed) == message
    with pytest.raises(AuthError, match="is not newer than") as replayed:
        verifier.open(KEY, "r0", sealed)
    assert replayed.value.reason == "replayed"
    later = signer.seal(KEY, message)
    assert verifier.open(KEY, "r0", later) == message
    # the signature covers the key expression: another receiver's, kind's or team's key does not open it
    for other in ("motlee/zt/r2/hello/r0", "motlee/zt/r1/map/r0", "motlee/other/r1/hello/r0"):
        fresh = Verifier(load_team_keys(keys, "r1", ("r0",)))
        with pytest.raises(AuthError, match="bad signature") as error:
            fresh.open(other, "r0", signer.seal(KEY, message))
        assert error.value.reason == "unauthenticated"


def test_every_flipped_byte_of_an_envelope_is_rejected(keys):
    signer = Signer(load_team_keys(keys, "r0", ()), epoch=7)
    sealed = signer.seal(KEY, encode_message(Hello("r0", T0)))
    for index in range(len(sealed)):
        tampered = bytearray(sealed)
        tampered[index] ^= 0x01
        verifier = Verifier(load_team_keys(keys, "r1", ("r0",)))
        with pytest.raises(AuthError) as error:
            verifier.open(KEY, "r0", bytes(tampered))
        assert error.value.reason == "unauthenticated", index
    for cut in range(len(sealed)):
        with pytest.raises(AuthError):
            Verifier(load_team_keys(keys, "r1", ("r0",))).open(KEY, "r0", sealed[:cut])


def test_forged_unsigned_and_unknown_senders_are_unauthenticated(keys):
    verifier = Verifier(load_team_keys(keys, "r1", ("r0",)))
    message = encode_message(Hello("r0", T0))
    mallory = Signer(load_team_keys(keys.parent / "mallory", "r0", ()))
    cases = [
        (mallory.seal(KEY, message), "r0", "bad signature for 'r0'"),
        (message, "r0", "not a signed envelope"),
        (Signer(load_team_keys(keys, "r2", ())).seal(KEY, message), "r0", "signed by 'r2' but published as 'r0'"),
        (Signer(load_team_keys(keys, "r2", ())).seal(KEY, message), "r2", "'r2' has no public key"),
    ]
    for payload, key_sender, text in cases:
        with pytest.raises(AuthError, match=text) as error:
            verifier.open(KEY, key_sender, payload)
        assert error.value.reason == "unauthenticated"


def test_a_new_session_of_a_sender_is_accepted_and_an_old_one_is_not(keys):
    verifier = Verifier(load_team_keys(keys, "r1", ("r0",)))
    message = encode_message(Hello("r0", T0))
    first, restarted = Signer(load_team_keys(keys, "r0", ()), 100), Signer(load_team_keys(keys, "r0", ()), 200)
    old = first.seal(KEY, message)
    verifier.open(KEY, "r0", first.seal(KEY, message))
    verifier.open(KEY, "r0", restarted.seal(KEY, message))
    with pytest.raises(AuthError, match="session 100 message 1 of 'r0' is not newer than \\(200, 1\\)"):
        verifier.open(KEY, "r0", old)


def test_key_files_are_checked_and_named(keys, tmp_path):
    with pytest.raises(FileNotFoundError, match="key directory not found"):
        load_team_keys(tmp_path / "nowhere", "r0", ())
    with pytest.raises(FileNotFoundError, match=r"r9\.key: private key not found"):
        load_team_keys(keys, "r9", ())
    with pytest.raises(FileNotFoundError, match=r"r9\.pub: public key not found"):
        load_team_keys(keys, "r0", ("r9",))
    loose = tmp_path / "loose"
    generate_keys(loose, ("r0",))
    os.chmod(private_key_path(loose, "r0"), 0o644)
    with pytest.raises(PermissionError, match=r"r0\.key: private key is readable by others \(mode 0644\)"):
        load_team_keys(loose, "r0", ())
    os.chmod(private_key_path(loose, "r0"), 0o600)
    private_key_path(loose, "r0").write_bytes(b"not a key")
    with pytest.raises(ValueError, match=r"r0\.key: not an unencrypted PEM private key"):
        load_team_keys(loose, "r0", ())
    broken = tmp_path / "broken"
    generate_keys(broken, ("r0", "r1"))
    public_key_path(broken, "r1").write_bytes(public_key_path(broken, "r1").read_bytes()[:40])
    with pytest.raises(ValueError, match=r"r1\.pub: not a PEM public key"):
        load_team_keys(broken, "r0", ("r1",))


def test_a_transport_without_keys_refuses_unless_insecure():
    with pytest.raises(ValueError, match="refusing to join the team unauthenticated: give the team's keys"):
        ZenohTransport(SCENARIO, "r0", ZenohSettings())


def authenticated(keys, port: int, *connect: int) -> ZenohSettings:
    return ZenohSettings(
        listen=(f"tcp/127.0.0.1:{port}",), connect=tuple(f"tcp/127.0.0.1:{p}" for p in connect), keys=str(keys)
    )


def test_an_authenticated_pair_hears_only_each_other(keys):
    """r0 and r1 with the team's keys; an insecure peer and one with a forged key, both pretending to be r0,
    are rejected as unauthenticated; a captured message replayed is rejected as replayed."""
    p0, p1, pm = free_ports(3)
    a = ZenohTransport(SCENARIO, "r0", authenticated(keys, p0, p1))
    b = mallory = forger = None
    try:
        b = ZenohTransport(SCENARIO, "r1", authenticated(keys, p1, p0))
        assert a.wait_for_neighbors(10) == {"r1"} and b.wait_for_neighbors(10, ["r0"]) == {"r0"}
        a.publish(Hello("r0", T0))
        assert collect(b, 1) == [Hello("r0", T0)]
        insecure = ZenohSettings(listen=(f"tcp/127.0.0.1:{pm}",), connect=(f"tcp/127.0.0.1:{p1}",), insecure=True)
        mallory = ZenohTransport(SCENARIO, "r0", insecure)
        assert wait_for(lambda: mallory.connected("r1"))
        mallory.publish(Hello("r0", T0 + 1))  # unsigned
        forger = Signer(load_team_keys(keys.parent / "mallory", "r0", ()))
        key = message_key("zt", "r1", "hello", "r0")
        mallory.publish_raw(key, forger.seal(key, encode_message(Hello("r0", T0 + 2))))
        captured = a._seal(key, encode_message(Hello("r0", T0 + 3)))
        a.publish_raw(key, captured)
        a.publish_raw(key, captured)  # the same bytes again
        assert wait_for(lambda: sum(b.rejected.values()) == 3)
        assert b.rejected == {"unauthenticated": 2, "replayed": 1}
        assert collect(b, 1) == [Hello("r0", T0 + 3)]
        assert a.stats()["envelope_bytes_sent"] == 86
    finally:
        for transport in (a, b, mallory):
            if transport is not None:
                transport.close()
