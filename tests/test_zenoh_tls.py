"""Zenoh over TLS on loopback, with zenoh's own access control, against the real service.

A throwaway certificate authority and certificates are made in the test (with the
``cryptography`` package, or the ``openssl`` command when it is missing; the tests skip when
neither is there).  The service (``create_app`` under uvicorn, its Zenoh peer listening on
``tls/127.0.0.1:<port>``) reads the zenoh configuration file of ``docs/deployment.md``:
TLS with client certificates (mutual TLS) and an ``access_control`` block that refuses
publications on ``fcm/*/frame`` and queries on ``fcm/targets/**`` from the certificate whose
common name is ``robot-blocked``.  A robot with the authority's certificate gets its results;
one without it, or with another authority's, reaches nothing within a bounded wait; the
blocked robot's frames never reach the service.
"""

from __future__ import annotations

import datetime
import ipaddress
import json
import shutil
import subprocess
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import httpx
import pytest
import zenoh
from fixture_frames import PCD
from servers import ThreadServer, copy_models, free_port, peer_settings

from client import wire
from client.errors import ConnectionFailed, DetectTimeout
from client.zenoh_sender import ZenohSender, zenoh_config
from service.app import create_app
from service.core.io import frame_from_pcd
from service.core.loading import load_detector
from service.core.results import detection_to_dict

pytestmark = pytest.mark.integration  # starts servers, sessions or commands

NO_SCOUTING = {"scouting/multicast/enabled": False, "scouting/gossip/enabled": False}
WAIT = 20.0  # a wait that should succeed
NOTHING = 1.5  # how long a refused robot waits for what it must not get
BLOCKED_CN = "robot-blocked"


# --------------------------------------------------------------------------------------------
# a throwaway PKI: a CA, the service's certificate (127.0.0.1, localhost) and robots' ones
# --------------------------------------------------------------------------------------------


def _with_cryptography(folder: Path, names: dict[str, bool]) -> None:
    from cryptography import x509
    from cryptography.hazmat.primitives import hashes, serialization
    from cryptography.hazmat.primitives.asymmetric import ec
    from cryptography.x509.oid import ExtendedKeyUsageOID, NameOID

    now = datetime.datetime.now(datetime.UTC)

    def write(name: str, key: Any, cert: Any) -> None:
        (folder / f"{name}.key").write_bytes(
            key.private_bytes(
                serialization.Encoding.PEM, serialization.PrivateFormat.PKCS8, serialization.NoEncryption()
            )
        )
        (folder / f"{name}.pem").write_bytes(cert.public_bytes(serialization.Encoding.PEM))

    def builder(subject: str, issuer: Any, key: Any) -> Any:
        return (
            x509.CertificateBuilder()
            .subject_name(x509.Name([x509.NameAttribute(NameOID.COMMON_NAME, subject)]))
            .issuer_name(issuer)
            .public_key(key.public_key())
            .serial_number(x509.random_serial_number())
            .not_valid_before(now - datetime.timedelta(minutes=5))
            .not_valid_after(now + datetime.timedelta(days=1))
        )

    ca_key = ec.generate_private_key(ec.SECP256R1())
    ca_name = x509.Name([x509.NameAttribute(NameOID.COMMON_NAME, "fcm-people test CA")])
    usage = dict.fromkeys(
        ("content_commitment", "key_encipherment", "data_encipherment", "key_agreement"), False
    )
    ca_cert = (
        builder("fcm-people test CA", ca_name, ca_key)
        .add_extension(x509.BasicConstraints(ca=True, path_length=None), critical=True)
        .add_extension(
            x509.KeyUsage(
                digital_signature=True,
                key_cert_sign=True,
                crl_sign=True,
                encipher_only=False,
                decipher_only=False,
                **usage,
            ),
            critical=True,
        )
        .sign(ca_key, hashes.SHA256())
    )
    write("ca", ca_key, ca_cert)
    for name, server in names.items():
        key = ec.generate_private_key(ec.SECP256R1())
        purpose = ExtendedKeyUsageOID.SERVER_AUTH if server else ExtendedKeyUsageOID.CLIENT_AUTH
        cert = (
            builder("localhost" if server else name, ca_cert.subject, key)
            .add_extension(x509.BasicConstraints(ca=False, path_length=None), critical=True)
            .add_extension(x509.ExtendedKeyUsage([purpose]), critical=False)
        )
        if server:
            cert = cert.add_extension(
                x509.SubjectAlternativeName(
                    [x509.DNSName("localhost"), x509.IPAddress(ipaddress.ip_address("127.0.0.1"))]
                ),
                critical=False,
            )
        write(name, key, cert.sign(ca_key, hashes.SHA256()))


def _with_openssl(folder: Path, names: dict[str, bool]) -> None:
    openssl = shutil.which("openssl")
    assert openssl is not None
    ec = ["-newkey", "ec", "-pkeyopt", "ec_paramgen_curve:prime256v1", "-nodes"]

    def run(*args: str) -> None:
        subprocess.run([openssl, *args], cwd=folder, check=True, capture_output=True, timeout=60)

    run("req", "-x509", *ec, "-keyout", "ca.key", "-out", "ca.pem", "-days", "1",
        "-subj", "/CN=fcm-people test CA",
        "-addext", "basicConstraints=critical,CA:TRUE",
        "-addext", "keyUsage=critical,digitalSignature,keyCertSign,cRLSign")  # fmt: skip
    for name, server in names.items():
        extensions = folder / f"{name}.ext"
        lines = ["basicConstraints=critical,CA:FALSE"]
        if server:
            lines += ["extendedKeyUsage=serverAuth", "subjectAltName=DNS:localhost,IP:127.0.0.1"]
        else:
            lines += ["extendedKeyUsage=clientAuth"]
        extensions.write_text("\n".join(lines) + "\n")
        subject = "/CN=localhost" if server else f"/CN={name}"
        run("req", *ec, "-keyout", f"{name}.key", "-out", f"{name}.csr", "-subj", subject)
        run("x509", "-req", "-in", f"{name}.csr", "-CA", "ca.pem", "-CAkey", "ca.key",
            "-CAcreateserial", "-days", "1", "-extfile", extensions.name, "-out", f"{name}.pem")  # fmt: skip


def _has_cryptography() -> bool:
    try:
        import cryptography  # noqa: F401
    except ImportError:
        return False
    return True


MAKERS: dict[str, tuple[Callable[[Path, dict[str, bool]], None], bool]] = {
    "cryptography": (_with_cryptography, _has_cryptography()),
    "openssl": (_with_openssl, shutil.which("openssl") is not None),
}


def make_pki(folder: Path, maker: str | None = None) -> Path:
    """``folder/ca.pem`` (+ ``.key``) and, signed by it, ``server``, ``robot-ok`` and
    ``robot-blocked`` (``.pem`` and ``.key``); with ``maker`` or the first one available."""
    available = [name for name, (_, present) in MAKERS.items() if present]
    if maker is None:
        if not available:
            pytest.skip("neither the cryptography package nor the openssl command is available")
        maker = available[0]
    elif maker not in available:
        pytest.skip(f"{maker} is not available")
    folder.mkdir(parents=True, exist_ok=True)
    MAKERS[maker][0](folder, {"server": True, "robot-ok": False, BLOCKED_CN: False})
    return folder


# --------------------------------------------------------------------------------------------
# the configurations: the service's file (as in docs/deployment.md) and the robots' overrides
# --------------------------------------------------------------------------------------------


def service_config(pki: Path) -> dict[str, Any]:
    """The service's zenoh configuration: TLS with client certificates, and access control."""
    return {
        "listen": {"endpoints": ["tls/0.0.0.0:7447"]},  # the command line's --listen wins
        "scouting": {"multicast": {"enabled": False}, "gossip": {"enabled": False}},
        "transport": {
            "link": {
                "protocols": ["tls"],
                "tls": {
                    "listen_private_key": str(pki / "server.key"),
                    "listen_certificate": str(pki / "server.pem"),
                    "root_ca_certificate": str(pki / "ca.pem"),  # checks the robots' certificates
                    "enable_mtls": True,
                },
            }
        },
        "access_control": {
            "enabled": True,
            "default_permission": "allow",
            "rules": [
                {
                    "id": "frames",
                    "permission": "deny",
                    "flows": ["ingress"],
                    "messages": ["put"],
                    "key_exprs": ["fcm/*/frame"],
                },
                {
                    "id": "targets",
                    "permission": "deny",
                    "flows": ["ingress"],
                    "messages": ["query"],
                    "key_exprs": ["fcm/targets/**"],
                },
            ],
            "subjects": [{"id": "blocked", "cert_common_names": [BLOCKED_CN]}],
            "policies": [{"rules": ["frames", "targets"], "subjects": ["blocked"]}],
        },
    }


def robot_tls(pki: Path, cert: str | None, ca: Path | None) -> dict[str, Any]:
    """A robot's ``transport/link/tls``: the authority to trust, and its own certificate."""
    tls: dict[str, Any] = {}
    if ca is not None:
        tls["root_ca_certificate"] = str(ca)
    if cert is not None:
        tls |= {
            "enable_mtls": True,
            "connect_private_key": str(pki / f"{cert}.key"),
            "connect_certificate": str(pki / f"{cert}.pem"),
        }
    return tls


def robot(
    endpoint: str, pki: Path, robot_id: str, *, cert: str | None, ca: Path | None, mode: str = "peer"
) -> ZenohSender:
    overrides = {**NO_SCOUTING, "transport/link/tls": robot_tls(pki, cert, ca)}
    return ZenohSender(robot_id, mode=mode, connect=[endpoint], overrides=overrides)


# --------------------------------------------------------------------------------------------
# fixtures
# --------------------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def pki(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return make_pki(tmp_path_factory.mktemp("pki"))


@pytest.fixture(scope="module")
def endpoint() -> str:
    return f"tls/127.0.0.1:{free_port()}"


@pytest.fixture(scope="module")
def server(pki: Path, endpoint: str, tmp_path_factory: pytest.TempPathFactory) -> Iterator[ThreadServer]:
    folder = tmp_path_factory.mktemp("tls")
    config = folder / "zenoh-tls.json5"
    config.write_text(json.dumps(service_config(pki), indent=2))
    settings = peer_settings(copy_models(folder), endpoint, folder, zenoh_config=config)
    with ThreadServer(create_app(settings)) as served:
        yield served


@pytest.fixture(scope="module")
def person_wire() -> tuple[bytes, dict[str, Any]]:
    """The frame of ``tests/fixtures/person.pcd`` (one person) as wire bytes, and the
    detector's own result for it."""
    frame = frame_from_pcd(PCD, frame_id="person")
    data = wire.encode_frame(frame.depth, intrinsics=frame.intrinsics, frame_id="person")
    return data, detection_to_dict(load_detector().detect(frame))


def _without_timings(result: Any) -> dict[str, Any]:
    return {k: v for k, v in dict(result).items() if k != "timings"}


# --------------------------------------------------------------------------------------------
# tests
# --------------------------------------------------------------------------------------------


@pytest.mark.parametrize("maker", list(MAKERS))
def test_generated_certificates_carry_a_tls_session(maker: str, tmp_path: Path) -> None:
    """Either generator's certificates work with zenoh: a TLS listener, a session trusting the CA."""
    folder = make_pki(tmp_path / maker, maker)
    endpoint = f"tls/127.0.0.1:{free_port()}"
    listen_tls = {
        "listen_private_key": str(folder / "server.key"),
        "listen_certificate": str(folder / "server.pem"),
    }
    listener = zenoh_config(listen=[endpoint], overrides={**NO_SCOUTING, "transport/link/tls": listen_tls})
    trusting = zenoh_config(
        connect=[endpoint],
        overrides={**NO_SCOUTING, "transport/link/tls": {"root_ca_certificate": str(folder / "ca.pem")}},
    )
    with zenoh.open(listener) as service:
        queryable = service.declare_queryable("t/ping", lambda query: query.reply("t/ping", b"pong"))
        with zenoh.open(trusting) as session:
            replies = list(session.get("t/ping", timeout=WAIT))
        queryable.undeclare()
    assert [r.ok.payload.to_bytes() for r in replies if r.ok is not None] == [b"pong"]


def test_a_robot_trusting_the_ca_gets_results_over_tls(
    server: ThreadServer, endpoint: str, pki: Path, person_wire: tuple[bytes, dict[str, Any]]
) -> None:
    data, expected = person_wire
    with robot(endpoint, pki, "tls-ok", cert="robot-ok", ca=pki / "ca.pem") as sender:
        assert sender.wait_for_service(WAIT)
        published = sender.send_and_wait(data, timeout=WAIT)
        answered = sender.detect(data, timeout=WAIT)
        assert isinstance(sender.targets(timeout=WAIT), list)
    assert published.frame_id == "person" and len(published.humans) == 1
    assert _without_timings(published.raw) == _without_timings(expected)
    assert _without_timings(answered.raw) == _without_timings(expected)


@pytest.mark.parametrize("trust", ["no CA", "another CA"])
def test_a_robot_without_the_ca_reaches_nothing(
    server: ThreadServer, endpoint: str, pki: Path, person_wire: tuple[bytes, dict[str, Any]],
    trust: str, tmp_path: Path,
) -> None:  # fmt: skip
    ca = None if trust == "no CA" else make_pki(tmp_path / "other") / "ca.pem"
    with robot(endpoint, pki, "tls-untrusting", cert="robot-ok", ca=ca) as sender:
        assert not sender.wait_for_service(NOTHING)
        with pytest.raises(DetectTimeout):
            sender.detect(person_wire[0], timeout=NOTHING)
        fid = sender.send(person_wire[0])
        with pytest.raises(DetectTimeout):
            sender.wait_result(fid, timeout=NOTHING)
    # a robot in client mode is told at once
    with pytest.raises(ConnectionFailed):
        robot(endpoint, pki, "tls-untrusting", cert="robot-ok", ca=ca, mode="client").open()


def test_a_plain_tcp_session_does_not_reach_the_tls_listener(server: ThreadServer, endpoint: str) -> None:
    tcp = endpoint.replace("tls/", "tcp/", 1)
    with pytest.raises(ConnectionFailed):
        ZenohSender("tls-plain", mode="client", connect=[tcp], overrides=NO_SCOUTING).open()


def test_access_control_refuses_the_blocked_certificate(
    server: ThreadServer, endpoint: str, pki: Path, person_wire: tuple[bytes, dict[str, Any]]
) -> None:
    data, expected = person_wire
    with robot(endpoint, pki, "tls-blocked", cert=BLOCKED_CN, ca=pki / "ca.pem") as sender:
        assert sender.wait_for_service(WAIT)  # the service's subscriber is declared to it ...
        fid = sender.send(data)
        with pytest.raises(DetectTimeout):  # ... but its publications are dropped at the service
            sender.wait_result(fid, timeout=NOTHING)
        with pytest.raises(DetectTimeout):  # and so are its target queries
            sender.targets(timeout=NOTHING)
        metrics = httpx.get(f"{server.url}/metrics", timeout=WAIT).text
        assert 'robot="tls-blocked"' not in metrics  # not one frame of it reached the service
        # what the rules do not name stays open to it: the detect query
        answered = sender.detect(data, timeout=WAIT)
    assert _without_timings(answered.raw) == _without_timings(expected)
    # a session without a certificate is refused by mutual TLS itself
    with pytest.raises(ConnectionFailed):
        robot(endpoint, pki, "tls-anonymous", cert=None, ca=pki / "ca.pem", mode="client").open()
