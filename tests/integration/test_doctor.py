"""`zswarm doctor`: each check says OK, WARN or FAIL in words, against a real
router on loopback, an endpoint where nothing listens, and certificates made
here (valid, expired, of another CA, with a key of another pair), read with
the cryptography package and with the openssl command. The checks on what
a swarm answers, without a network, are in tests/unit/test_doctor_checks.py."""

from __future__ import annotations

import json
import threading
import time
from collections.abc import Iterator
from datetime import UTC, datetime, timedelta
from pathlib import Path

import pytest
import zenoh
from helpers import args_for, by_status

from zswarm import doctor, wire
from zswarm.net import lifecycle
from zswarm.testing import free_port

pytest.importorskip("cryptography")
from cryptography import x509
from cryptography.hazmat.primitives import hashes, serialization
from cryptography.hazmat.primitives.asymmetric import ec
from cryptography.x509.oid import NameOID

NOW = datetime.now(UTC)
BACKENDS = [False, True]  # prefer_openssl: cryptography, then the openssl command


# ---------------------------------------------------------------- certificates


def new_key() -> ec.EllipticCurvePrivateKey:
    return ec.generate_private_key(ec.SECP256R1())


Key = ec.EllipticCurvePrivateKey


def make_cert(subject: str, key: Key, issuer: str, issuer_key: Key, *, ca: bool,
              start: datetime = NOW - timedelta(days=1),
              end: datetime = NOW + timedelta(days=365)) -> x509.Certificate:  # fmt: skip
    return (
        x509.CertificateBuilder()
        .subject_name(x509.Name([x509.NameAttribute(NameOID.COMMON_NAME, subject)]))
        .issuer_name(x509.Name([x509.NameAttribute(NameOID.COMMON_NAME, issuer)]))
        .public_key(key.public_key())
        .serial_number(x509.random_serial_number())
        .not_valid_before(start)
        .not_valid_after(end)
        .add_extension(x509.BasicConstraints(ca=ca, path_length=None), critical=True)
        .sign(issuer_key, hashes.SHA256())
    )


def write_cert(path: Path, cert: x509.Certificate) -> Path:
    path.write_bytes(cert.public_bytes(serialization.Encoding.PEM))
    return path


def write_key(path: Path, key: ec.EllipticCurvePrivateKey, password: bytes | None = None) -> Path:
    enc = serialization.BestAvailableEncryption(password) if password else serialization.NoEncryption()
    path.write_bytes(key.private_bytes(serialization.Encoding.PEM, serialization.PrivateFormat.PKCS8, enc))
    path.chmod(0o600)
    return path


class Pki:
    def __init__(self, d: Path) -> None:
        self.dir = d
        self.ca_key, self.key = new_key(), new_key()
        self.ca = write_cert(
            d / "ca.pem", make_cert("zswarm-ca", self.ca_key, "zswarm-ca", self.ca_key, ca=True)
        )
        self.cert = write_cert(
            d / "router.pem", make_cert("router", self.key, "zswarm-ca", self.ca_key, ca=False)
        )
        self.key_path = write_key(d / "router.key", self.key)


@pytest.fixture
def pki(tmp_path: Path) -> Pki:
    return Pki(tmp_path)


@pytest.mark.parametrize("openssl", BACKENDS, ids=["cryptography", "openssl"])
def test_good_files_pass(pki: Pki, openssl: bool) -> None:
    checks = doctor.check_tls(pki.ca, pki.cert, pki.key_path, prefer_openssl=openssl)
    got = by_status(checks)
    assert "FAIL" not in got and "WARN" not in got, got
    assert any("signed by the CA" in line for line in got["OK"])
    assert any("matches the certificate" in line for line in got["OK"])


@pytest.mark.parametrize("openssl", BACKENDS, ids=["cryptography", "openssl"])
def test_an_expired_certificate_fails_and_one_expiring_soon_warns(pki: Pki, openssl: bool) -> None:
    old = write_cert(pki.dir / "old.pem", make_cert("router", pki.key, "zswarm-ca", pki.ca_key, ca=False,
                     start=NOW - timedelta(days=400), end=NOW - timedelta(days=2)))  # fmt: skip
    got = by_status(doctor.check_tls(pki.ca, old, pki.key_path, prefer_openssl=openssl))
    assert [line for line in got["FAIL"] if "expired on" in line], got
    soon = write_cert(pki.dir / "soon.pem", make_cert("router", pki.key, "zswarm-ca", pki.ca_key, ca=False,
                      end=NOW + timedelta(days=5)))  # fmt: skip
    got = by_status(doctor.check_tls(pki.ca, soon, pki.key_path, prefer_openssl=openssl))
    assert "FAIL" not in got and [line for line in got["WARN"] if "expires on" in line], got
    later = make_cert("router", pki.key, "zswarm-ca", pki.ca_key, ca=False, start=NOW + timedelta(days=3))
    future = write_cert(pki.dir / "future.pem", later)
    got = by_status(doctor.check_tls(None, future, None, prefer_openssl=openssl))
    assert [line for line in got["FAIL"] if "not valid before" in line], got


@pytest.mark.parametrize("openssl", BACKENDS, ids=["cryptography", "openssl"])
def test_a_key_of_another_pair_fails(pki: Pki, openssl: bool) -> None:
    other = write_key(pki.dir / "other.key", new_key())
    got = by_status(doctor.check_tls(pki.ca, pki.cert, other, prefer_openssl=openssl))
    assert [line for line in got["FAIL"] if "is not the key of the certificate" in line], got


@pytest.mark.parametrize("openssl", BACKENDS, ids=["cryptography", "openssl"])
def test_a_certificate_of_another_ca_fails(pki: Pki, openssl: bool) -> None:
    rogue_key = new_key()
    rogue_ca = write_cert(
        pki.dir / "rogue.pem", make_cert("zswarm-ca", rogue_key, "zswarm-ca", rogue_key, ca=True)
    )
    got = by_status(doctor.check_tls(rogue_ca, pki.cert, pki.key_path, prefer_openssl=openssl))
    assert [line for line in got["FAIL"] if "is not signed by the CA" in line], got
    got = by_status(doctor.check_tls(pki.cert, pki.cert, None, prefer_openssl=openssl))
    assert [line for line in got["FAIL"] if "not a certificate authority" in line], got


@pytest.mark.parametrize("openssl", BACKENDS, ids=["cryptography", "openssl"])
def test_unreadable_wrong_and_encrypted_files_are_named(pki: Pki, openssl: bool) -> None:
    junk = pki.dir / "junk.pem"
    junk.write_text("not a certificate\n")
    locked = write_key(pki.dir / "locked.key", new_key(), password=b"secret")
    loose = write_key(pki.dir / "loose.key", pki.key)
    loose.chmod(0o644)
    got = by_status(doctor.check_tls(pki.dir / "missing.pem", junk, locked, prefer_openssl=openssl))
    fails = "\n".join(got["FAIL"])
    assert "missing.pem does not exist" in fails
    assert "junk.pem is not a PEM certificate" in fails
    assert "locked.key is encrypted with a passphrase" in fails
    got = by_status(doctor.check_tls(None, pki.cert, loose, prefer_openssl=openssl))
    assert [line for line in got["WARN"] if "readable by others (mode 0644)" in line], got
    assert doctor.check_tls(None, None, None)[0].status is doctor.Status.SKIP


# ---------------------------------------------------------------- over real Zenoh on loopback


def router_conf(endpoint: str) -> zenoh.Config:
    conf = zenoh.Config()
    conf.insert_json5("mode", '"router"')
    conf.insert_json5("listen/endpoints", json.dumps([endpoint]))
    conf.insert_json5("scouting/multicast/enabled", "false")
    conf.insert_json5("transport/shared_memory/enabled", "false")
    return conf


def client_conf(endpoint: str) -> zenoh.Config:
    conf = zenoh.Config()
    conf.insert_json5("mode", '"client"')
    conf.insert_json5("connect/endpoints", json.dumps([endpoint]))
    conf.insert_json5("scouting/multicast/enabled", "false")
    conf.insert_json5("transport/shared_memory/enabled", "false")
    return conf


@pytest.fixture
def router() -> Iterator[str]:
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    session = zenoh.open(router_conf(endpoint))
    try:
        yield endpoint
    finally:
        session.close()


def test_an_endpoint_where_nothing_listens_fails_fast_in_words() -> None:
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    start = time.monotonic()
    checks = doctor.diagnose(args_for("--connect", endpoint, "--timeout", "1"), lambda c: None)
    took = time.monotonic() - start
    got = by_status(checks)
    assert [line for line in got["FAIL"] if "nothing listens on 127.0.0.1" in line and "refused" in line], got
    assert took < 3.0, f"the doctor took {took:.1f} s to say so"
    # The promise here is the words of a session that fails, not the default
    # wait's length (10 s, tests/unit/test_doctor_checks.py): a 1 s wait says the same.
    args = args_for("--connect", endpoint, "--timeout", "1", "--connect-timeout", "1")
    session, check = doctor.open_session(args)
    assert session is None and check.status is doctor.Status.FAIL and "no Zenoh session" in check.text
    bad = args_for("--connect", "tcp/no-such-host.invalid:7447", "--timeout", "1")
    got = by_status(doctor.diagnose(bad, lambda c: None))
    assert [line for line in got["FAIL"] if "cannot resolve the host name" in line], got


def test_a_live_swarm_is_listed_with_versions_and_clocks(router: str) -> None:
    keys = wire.Keys("lab")
    with zenoh.open(client_conf(router)) as proc:
        # a world and two agents as the runtime's processes show themselves
        held = [proc.liveliness().declare_token(k) for k in (keys.world_alive, keys.agent_alive(0),
                                                             keys.agent_alive(1))]  # fmt: skip
        answer = lifecycle.info_answer("world")

        def on_query(q: zenoh.Query) -> None:
            q.reply(q.key_expr, answer(b"")[0])
            q.drop()

        queryable = proc.declare_queryable(keys.info("world"), on_query)
        pub = proc.declare_publisher(keys.event("world"))

        ticks = proc.declare_publisher(keys.tick)

        stop = threading.Event()

        def keep_saying() -> None:  # an Event from a clock 5 s ahead, and ticks the router stamps
            while not stop.is_set():
                event = wire.Event(t=3, wall=time.time() + 5.0, source="world", kind="agent_join",
                                   subject="agent/1", detail={})  # fmt: skip
                pub.put(event.encode())
                ticks.put(b"a tick")
                stop.wait(0.1)

        saying = threading.Thread(target=keep_saying, daemon=True)
        saying.start()
        lines: list[str] = []
        args = args_for("--connect", router, "--swarm", "lab", "--agents", "3", "--listen-time", "1.0")
        checks = doctor.diagnose(args, lambda c: lines.append(c.line()))
        stop.set()
        saying.join()
        queryable.undeclare()
        del held
    got = by_status(checks)
    assert lines == [c.line() for c in checks], "each check is printed as it is known"
    ok = "\n".join(got["OK"])
    assert "127.0.0.1" in ok and "accepts TCP connections" in ok and "connected to router" in ok
    assert "on swarm 'lab': world, agents 0-1 (2)" in ok
    assert "agents 2 of 3 are not alive" in "\n".join(got["WARN"])
    assert "1 processes run zswarm" in ok
    assert "alive but silent to the info query: agent/0, agent/1" in "\n".join(got["WARN"])
    assert [line for line in got["OK"] if "world on " in line and "info query" in line], got
    (event,) = [line for line in got["WARN"] if "world is +" in line and "an Event's wall" in line]
    assert 4900 < float(event.split("+")[1].split(" ms")[0]) <= 5000, event
    assert [line for line in got["OK"] if "(the router)" in line and "timestamp on a Tick" in line], got
    assert "FAIL" not in got, got


def test_multicast_scouting_on_loopback_finds_its_own_peer() -> None:
    address = f"224.0.0.224:{free_port()}"
    (check,) = doctor.check_multicast("127.0.0.1", address, 3.0)
    assert check.status is doctor.Status.OK, check.line()
    assert "scouting works on 127.0.0.1" in check.text


