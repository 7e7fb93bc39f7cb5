"""Zenoh TLS (mutual authentication) and access control through a Zenoh config file (``--zenoh-config``).

Certificates come from a throw-away CA made with the ``openssl`` command (the test is skipped without it).
With :func:`~motlee_graph.transport.zenoh.access_control_policy`, a peer holding a valid certificate of the
same CA but another name cannot speak for a robot.
"""

from __future__ import annotations

import json
import shutil
import subprocess
import time

import pytest
from test_zenoh_transport import collect

from motlee_graph.io.messages import Scenario
from motlee_graph.runtime.launcher import free_ports
from motlee_graph.transport.messages import Hello
from motlee_graph.transport.wire import encode_message
from motlee_graph.transport.zenoh import ZenohSettings, ZenohTransport, access_control_policy, zenoh_config

pytestmark = pytest.mark.skipif(shutil.which("openssl") is None, reason="needs the openssl command")

TEAM = "secure"
SCENARIO = Scenario(name=TEAM, robots=("r0", "r1"), rate_hz=10.0, object_class="person")


def openssl(*args: str, cwd) -> None:
    subprocess.run(["openssl", *args], cwd=cwd, check=True, capture_output=True, timeout=60)


@pytest.fixture(scope="module")
def pki(tmp_path_factory):
    """A CA and a certificate (CN = name, SAN localhost/127.0.0.1) for r0, r1 and mallory."""
    d = tmp_path_factory.mktemp("pki")
    openssl("req", "-x509", "-newkey", "rsa:2048", "-nodes", "-keyout", "ca.key", "-out", "ca.pem", "-days", "2",
            "-subj", "/CN=motlee-test-ca", cwd=d)  # fmt: skip
    for name in ("r0", "r1", "mallory"):
        (d / f"{name}.ext").write_text(
            "subjectAltName=DNS:localhost,IP:127.0.0.1\nbasicConstraints=CA:FALSE\n"
            "keyUsage=digitalSignature,keyEncipherment\nextendedKeyUsage=serverAuth,clientAuth\n"
        )
        openssl("req", "-newkey", "rsa:2048", "-nodes", "-keyout", f"{name}.key", "-out", f"{name}.csr",
                "-subj", f"/CN={name}", cwd=d)  # fmt: skip
        openssl("x509", "-req", "-in", f"{name}.csr", "-CA", "ca.pem", "-CAkey", "ca.key", "-CAcreateserial",
                "-out", f"{name}.pem", "-days", "2", "-extfile", f"{name}.ext", cwd=d)  # fmt: skip
    return d


def config_file(pki, name: str, acl: bool) -> str:
    config = {
        "transport": {
            "link": {
                "tls": {
                    "root_ca_certificate": str(pki / "ca.pem"),
                    "listen_private_key": str(pki / f"{name}.key"),
                    "listen_certificate": str(pki / f"{name}.pem"),
                    "connect_private_key": str(pki / f"{name}.key"),
                    "connect_certificate": str(pki / f"{name}.pem"),
                    "enable_mtls": True,
                }
            }
        }
    }
    if acl:
        config["access_control"] = access_control_policy(TEAM, SCENARIO.robots)
    path = pki / f"{name}{'_acl' if acl else ''}.json5"
    path.write_text(json.dumps(config, indent=1))
    return str(path)


def tls(port: int) -> str:
    return f"tls/localhost:{port}"


@pytest.mark.parametrize("acl", [False, True])
def test_mutual_tls_team_and_an_impostor(pki, acl):
    p0, p1, pm = free_ports(3)
    a = ZenohTransport(
        SCENARIO, "r0", ZenohSettings((tls(p0),), (tls(p1),), config_file=config_file(pki, "r0", acl), insecure=True)
    )
    b = mallory = None
    try:
        b = ZenohTransport(
            SCENARIO,
            "r1",
            ZenohSettings((tls(p1),), (tls(p0),), config_file=config_file(pki, "r1", acl), insecure=True),
        )
        assert a.wait_for_neighbors(15) == {"r1"} and b.wait_for_neighbors(15) == {"r0"}
        a.publish(Hello("r0", 1.0))
        assert collect(b, 1) == [Hello("r0", 1.0)]
        # mallory: a certificate of the same CA, but named mallory; pretends to be r0
        import zenoh

        mallory = zenoh.open(
            zenoh_config(ZenohSettings((tls(pm),), (tls(p1),), config_file=config_file(pki, "mallory", False)))
        )
        forged = encode_message(Hello("r0", 2.0))
        deadline = time.monotonic() + 5
        got: list = []
        while time.monotonic() < deadline and not got:
            mallory.put(f"motlee/{TEAM}/r1/hello/r0", forged)
            got = collect(b, 1, timeout=0.3)
        if acl:
            assert got == [], "access control must drop a peer speaking for another robot"
        else:
            assert got and got[0] == Hello("r0", 2.0)  # TLS alone authenticates the link, not the sender
        a.publish(Hello("r0", 3.0))
        assert Hello("r0", 3.0) in collect(b, 1)
    finally:
        if mallory is not None:
            mallory.close()
        a.close()
        if b is not None:
            b.close()


def test_plain_tcp_peer_cannot_join_a_tls_team(pki):
    p0, p1 = free_ports(2)
    a = ZenohTransport(
        SCENARIO, "r0", ZenohSettings((tls(p0),), (), config_file=config_file(pki, "r0", True), insecure=True)
    )
    try:
        b = ZenohTransport(
            SCENARIO, "r1", ZenohSettings((f"tcp/127.0.0.1:{p1}",), (f"tcp/localhost:{p0}",), insecure=True)
        )
        try:
            assert b.wait_for_neighbors(2) == set()
        finally:
            b.close()
    finally:
        a.close()
