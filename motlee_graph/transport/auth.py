"""Authenticated robot-to-robot messages: per-robot Ed25519 signing keys and a team keyring of public keys.

Every message a node puts on the network is sealed in an *envelope* signed with the sender's private key;
a receiver opens it with the sender's public key from its keyring, and only then decodes the message.

Why this design (and not a team-wide shared key or pairwise MACs): with one key per robot, a robot can only
ever speak for itself, even if another robot of the team is compromised; a robot's public key can be
handed to every teammate openly (only its own ``.key`` file is secret, and it never leaves the robot);
adding a robot means adding one public key everywhere, not a new secret per pair; and a map share or a
hello sent to several neighbours is signed once per copy with the same key. Ed25519 signatures are 64
bytes, deterministic, and take tens of microseconds to make and check.

Envelope layout (little-endian)::

    magic     2 bytes  b"MA"
    version   u8       ENVELOPE_VERSION (1)
    signer    u8 byte count + UTF-8 name of the sending robot
    epoch     u64      the sender's session: wall-clock nanoseconds when its transport opened
    sequence  u64      per-sender counter, +1 for every message of the session (all receivers share it)
    message   bytes    the wire message (:mod:`motlee_graph.transport.wire`)
    signature 64 bytes Ed25519 over  DOMAIN + u16 key length + key expression + every byte above

The signature covers the Zenoh key expression, so a message signed for ``motlee/T/r1/tracks/r0`` cannot be
replayed onto another receiver's, kind's or team's key. A receiver accepts ``(epoch, sequence)`` of a
sender only when it is greater than the last one it accepted from that sender, so a recorded message
cannot be replayed either; a restarted sender starts a new, later epoch. (If a robot's clock steps back
across its own restart, its teammates reject its new session as replayed until they restart too.)

Key files, in one directory (``--keys DIR``): ``<robot>.key``, this robot's private key (PEM, PKCS#8,
readable by its owner only: a key file that the group or others may read is refused, as ssh does), and
``<robot>.pub`` for every robot of the team (PEM SubjectPublicKeyInfo). ``openssl genpkey -algorithm
ed25519`` and ``openssl pkey -pubout`` make the same files; :func:`generate_keys` writes them.
"""

from __future__ import annotations

import os
import stat
import struct
import threading
import time
from collections.abc import Iterable, Mapping
from dataclasses import dataclass, field
from pathlib import Path

from ..extras import require

__all__ = [
    "AUTH_FEATURE",
    "DOMAIN",
    "ENVELOPE_MAGIC",
    "ENVELOPE_VERSION",
    "AuthError",
    "Signer",
    "TeamKeys",
    "Verifier",
    "generate_keys",
    "load_team_keys",
    "private_key_path",
    "public_key_path",
]

AUTH_FEATURE = "authenticated Zenoh teams (motlee-graph node --keys, launch)"
ENVELOPE_MAGIC = b"MA"
ENVELOPE_VERSION = 1
DOMAIN = b"motlee_graph envelope v1\x00"
_SIGNATURE = 64
_COUNTERS = struct.Struct("<QQ")
_MIN_SIZE = 2 + 1 + 2 + _COUNTERS.size + _SIGNATURE  # with a one-byte signer name and an empty message


class AuthError(ValueError):
    """A payload that is not a valid envelope of an authorised sender. ``reason`` is ``unauthenticated``
    (not an envelope, unknown signer, bad signature, signer other than the key's sender) or ``replayed``."""

    def __init__(self, reason: str, detail: str):
        super().__init__(detail)
        self.reason = reason


def private_key_path(directory: str | Path, robot: str) -> Path:
    return Path(directory) / f"{robot}.key"


def public_key_path(directory: str | Path, robot: str) -> Path:
    return Path(directory) / f"{robot}.pub"


def _crypto():
    require("cryptography", "zenoh", AUTH_FEATURE)
    from cryptography.hazmat.primitives import serialization
    from cryptography.hazmat.primitives.asymmetric import ed25519

    return serialization, ed25519


def _write_new(path: Path, data: bytes, mode: int) -> None:
    """Create ``path`` with ``mode`` from the start (never a moment with wider permissions); refuse to
    overwrite an existing file."""
    try:
        fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_EXCL, mode)
    except FileExistsError:
        raise FileExistsError(f"{path}: a key file already exists; remove it first to make a new key") from None
    with os.fdopen(fd, "wb") as stream:
        stream.write(data)


def generate_keys(directory: str | Path, robots: Iterable[str]) -> Path:
    """Write a new key pair per robot into ``directory`` (created with mode 0700): ``<robot>.key`` with
    mode 0600 and ``<robot>.pub`` with mode 0644. Returns the directory."""
    serialization, ed25519 = _crypto()
    directory = Path(directory)
    directory.mkdir(mode=0o700, parents=True, exist_ok=True)
    for robot in robots:
        key = ed25519.Ed25519PrivateKey.generate()
        private = key.private_bytes(
            serialization.Encoding.PEM, serialization.PrivateFormat.PKCS8, serialization.NoEncryption()
        )
        public = key.public_key().public_bytes(
            serialization.Encoding.PEM, serialization.PublicFormat.SubjectPublicKeyInfo
        )
        _write_new(private_key_path(directory, robot), private, 0o600)
        _write_new(public_key_path(directory, robot), public, 0o644)
    return directory


def _read_key_file(path: Path, what: str) -> bytes:
    if not path.is_file():
        raise FileNotFoundError(f"{path}: {what} not found")
    return path.read_bytes()


def _load_private(path: Path):
    serialization, ed25519 = _crypto()
    data = _read_key_file(path, "private key")
    mode = stat.S_IMODE(path.stat().st_mode)
    if mode & 0o077:
        raise PermissionError(
            f"{path}: private key is readable by others (mode {mode:04o}); chmod 600 {path} and keep it secret"
        )
    try:
        key = serialization.load_pem_private_key(data, password=None)
    except (ValueError, TypeError) as error:
        raise ValueError(f"{path}: not an unencrypted PEM private key ({error})") from None
    if not isinstance(key, ed25519.Ed25519PrivateKey):
        raise ValueError(f"{path}: not an Ed25519 private key ({type(key).__name__})")
    return key


def _load_public(path: Path):
    serialization, ed25519 = _crypto()
    data = _read_key_file(path, "public key")
    try:
        key = serialization.load_pem_public_key(data)
    except (ValueError, TypeError) as error:
        raise ValueError(f"{path}: not a PEM public key ({error})") from None
    if not isinstance(key, ed25519.Ed25519PublicKey):
        raise ValueError(f"{path}: not an Ed25519 public key ({type(key).__name__})")
    return key


@dataclass(frozen=True)
class TeamKeys:
    """Robot ``robot``'s private key and the public keys of the robots it hears (its keyring)."""

    robot: str
    private_key: object = field(repr=False)
    public_keys: Mapping[str, object] = field(repr=False)


def load_team_keys(directory: str | Path, robot: str, peers: Iterable[str]) -> TeamKeys:
    """``<robot>.key`` and ``<peer>.pub`` of every peer from ``directory``; a missing, unreadable or
    wrongly protected file raises an error naming it."""
    directory = Path(directory)
    if not directory.is_dir():
        raise FileNotFoundError(f"{directory}: key directory not found")
    private = _load_private(private_key_path(directory, robot))
    public = {peer: _load_public(public_key_path(directory, peer)) for peer in peers}
    return TeamKeys(robot, private, public)


class Signer:
    """Seals this robot's messages; one per session (its ``epoch``), counting every message it sends."""

    def __init__(self, keys: TeamKeys, epoch: int | None = None):
        self.robot = keys.robot
        self._key = keys.private_key
        self._name = keys.robot.encode("utf-8")
        if not 0 < len(self._name) < 256:
            raise ValueError(f"robot name {keys.robot!r} must be 1-255 bytes of UTF-8")
        self.epoch = time.time_ns() if epoch is None else epoch
        self._sequence = 0
        self._lock = threading.Lock()

    def seal(self, key: str, message: bytes) -> bytes:
        """The envelope of ``message`` for the key expression ``key``."""
        with self._lock:
            self._sequence += 1
            sequence = self._sequence
        head = ENVELOPE_MAGIC + bytes([ENVELOPE_VERSION, len(self._name)]) + self._name
        body = head + _COUNTERS.pack(self.epoch, sequence) + bytes(message)
        return body + self._key.sign(_signed_bytes(key, body))


def _signed_bytes(key: str, body: bytes) -> bytes:
    key_bytes = key.encode("utf-8")
    return DOMAIN + struct.pack("<H", len(key_bytes)) + key_bytes + body


class Verifier:
    """Opens envelopes from the robots of a keyring and rejects replays. Thread-safe."""

    def __init__(self, keys: TeamKeys):
        self._public = dict(keys.public_keys)
        self._last: dict[str, tuple[int, int]] = {}
        self._lock = threading.Lock()

    def open(self, key: str, key_sender: str, payload: bytes) -> bytes:
        """The wire message in ``payload``, put on ``key`` as ``key_sender``; :class:`AuthError` if the
        envelope is malformed, not signed by ``key_sender``'s key for this key, or not newer than the last
        one accepted from it."""
        # one guard after another, in the order the envelope is read; each says what is wrong
        payload = bytes(payload)
        if len(payload) < _MIN_SIZE or payload[:2] != ENVELOPE_MAGIC:
            raise AuthError("unauthenticated", "not a signed envelope (sent without the team's keys?)")
        if payload[2] != ENVELOPE_VERSION:
            raise AuthError("unauthenticated", f"envelope version {payload[2]}, this node reads {ENVELOPE_VERSION}")
        size = payload[3]
        end = 4 + size + _COUNTERS.size
        if size == 0 or end + _SIGNATURE > len(payload):
            raise AuthError("unauthenticated", "truncated envelope")
        signer = payload[4 : 4 + size].decode("utf-8", errors="replace")
        if signer != key_sender:
            raise AuthError("unauthenticated", f"signed by {signer!r} but published as {key_sender!r}")
        public = self._public.get(signer)
        if public is None:
            raise AuthError("unauthenticated", f"{signer!r} has no public key in this node's keyring")
        body, signature = payload[:-_SIGNATURE], payload[-_SIGNATURE:]
        try:
            public.verify(signature, _signed_bytes(key, body))
        except Exception:  # cryptography's InvalidSignature; nothing a peer sends may escape
            raise AuthError("unauthenticated", f"bad signature for {signer!r} on this key") from None
        counters = _COUNTERS.unpack_from(body, 4 + size)
        with self._lock:
            last = self._last.get(signer)
            if last is not None and counters <= last:
                raise AuthError(
                    "replayed", f"session {counters[0]} message {counters[1]} of {signer!r} is not newer than {last}"
                )
            self._last[signer] = counters
        return body[end:]
