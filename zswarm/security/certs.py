"""A swarm's secure set-up in one folder: a certificate authority, the
router's and every process's certificates (mutual TLS), the passwords and
access-control rules of `zswarm acl`, and the world's attestation key.

`make_secure_dir(out, swarm, n_agents)` writes them into `out`, private keys
and files holding passwords readable by their owner only. The files, and
the certificates' algorithm and lifetime, are in docs/deployment.md, "One
flag: `zswarm up --secure`" and "Security: keys, records and costs".
"""

from __future__ import annotations

import datetime
import ipaddress
import os
import re
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

from cryptography import x509
from cryptography.hazmat.primitives import hashes, serialization
from cryptography.hazmat.primitives.asymmetric import ec
from cryptography.x509.oid import ExtendedKeyUsageOID, NameOID

from zswarm.security import acl, attest

DEFAULT_HOSTS = ("127.0.0.1", "localhost")
_LABEL = r"[A-Za-z0-9]([A-Za-z0-9-]{0,61}[A-Za-z0-9])?"
_HOST_RE = re.compile(rf"{_LABEL}(\.{_LABEL})*")


@dataclass(frozen=True)
class SecureFiles:
    """Where everything of `make_secure_dir` is: configs by user name, and the rest."""

    folder: Path
    configs: dict[str, Path]  # "router" and every user: its --zenoh-config file
    ca: Path
    sign_key: Path  # the world's only
    verify_key: Path  # every agent's


def write_private(path: Path, data: bytes) -> None:
    """Write a key or a password file readable by its owner only (0600 from the start)."""
    tmp = path.with_name(path.name + ".tmp")
    fd = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o600)
    with os.fdopen(fd, "wb") as f:
        f.write(data)
    os.replace(tmp, path)


def _key_pem(key: ec.EllipticCurvePrivateKey) -> bytes:
    return key.private_bytes(
        serialization.Encoding.PEM, serialization.PrivateFormat.PKCS8, serialization.NoEncryption()
    )


def _name(common_name: str) -> x509.Name:
    return x509.Name([x509.NameAttribute(NameOID.COMMON_NAME, common_name)])


def _san(host: str) -> x509.GeneralName:
    try:
        return x509.IPAddress(ipaddress.ip_address(host))
    except ValueError:
        return x509.DNSName(host)


_CA_USAGE = x509.KeyUsage(
    digital_signature=True,
    key_cert_sign=True,
    crl_sign=True,
    content_commitment=False,
    key_encipherment=False,
    data_encipherment=False,
    key_agreement=False,
    encipher_only=False,
    decipher_only=False,
)


class Authority:
    """A certificate authority that signs the swarm's certificates."""

    def __init__(self, swarm: str, days: int) -> None:
        self.days = days
        self.key = ec.generate_private_key(ec.SECP256R1())
        self.name = _name(f"zswarm {swarm} CA")
        now = datetime.datetime.now(datetime.UTC)
        self.cert = (
            x509.CertificateBuilder()
            .subject_name(self.name)
            .issuer_name(self.name)
            .public_key(self.key.public_key())
            .serial_number(x509.random_serial_number())
            .not_valid_before(now - datetime.timedelta(minutes=5))
            .not_valid_after(now + datetime.timedelta(days=days))
            .add_extension(x509.BasicConstraints(ca=True, path_length=0), critical=True)
            .add_extension(_CA_USAGE, critical=True)
            .add_extension(x509.SubjectKeyIdentifier.from_public_key(self.key.public_key()), critical=False)
            .sign(self.key, hashes.SHA256())
        )

    def issue(self, common_name: str, hosts: Sequence[str] = ()) -> tuple[bytes, bytes]:
        """A leaf certificate (PEM) and its key (PEM): a server's for `hosts`, else a client's."""
        key = ec.generate_private_key(ec.SECP256R1())
        now = datetime.datetime.now(datetime.UTC)
        usage = ExtendedKeyUsageOID.SERVER_AUTH if hosts else ExtendedKeyUsageOID.CLIENT_AUTH
        builder = (
            x509.CertificateBuilder()
            .subject_name(_name(common_name))
            .issuer_name(self.name)
            .public_key(key.public_key())
            .serial_number(x509.random_serial_number())
            .not_valid_before(now - datetime.timedelta(minutes=5))
            .not_valid_after(now + datetime.timedelta(days=self.days))
            .add_extension(x509.BasicConstraints(ca=False, path_length=None), critical=True)
            .add_extension(x509.ExtendedKeyUsage([usage]), critical=False)
            .add_extension(
                x509.AuthorityKeyIdentifier.from_issuer_public_key(self.key.public_key()), critical=False
            )
        )
        # A client certificate names its user too: rustls wants some subject alternative name.
        sans = [_san(h) for h in hosts] if hosts else [x509.DNSName(common_name)]
        builder = builder.add_extension(x509.SubjectAlternativeName(sans), critical=False)
        cert = builder.sign(self.key, hashes.SHA256())
        return cert.public_bytes(serialization.Encoding.PEM), _key_pem(key)


def make_secure_dir(
    out: Path, swarm: str, n_agents: int, hosts: Sequence[str] = DEFAULT_HOSTS, days: int = 825
) -> SecureFiles:
    """Everything a secure swarm needs, written into `out` (see the module's docstring)."""
    if not 1 <= days <= 3650:
        raise ValueError(f"days={days}: certificates live 1 to 3650 days")
    for host in hosts:
        if not (_is_ip(host) or _HOST_RE.fullmatch(host)):
            raise ValueError(f"host {host!r} is neither a host name nor an IP address")
    out.mkdir(parents=True, exist_ok=True)
    os.chmod(out, 0o700)
    ca = Authority(swarm, days)
    (out / "ca.pem").write_bytes(ca.cert.public_bytes(serialization.Encoding.PEM))
    write_private(out / "ca.key", _key_pem(ca.key))
    cert, key = ca.issue("router", hosts=list(dict.fromkeys([*DEFAULT_HOSTS, *hosts])))
    (out / "router.pem").write_bytes(cert)
    write_private(out / "router.key", key)
    certs: dict[str, tuple[Path, Path]] = {}
    for user in acl.users(n_agents):
        cert, key = ca.issue(user)
        (out / f"{user}.pem").write_bytes(cert)
        write_private(out / f"{user}.key", key)
        certs[user] = (out / f"{user}.pem", out / f"{user}.key")
    tls = acl.Tls(ca=out / "ca.pem", router=(out / "router.pem", out / "router.key"), clients=certs)
    configs = acl.write_configs(out, swarm, n_agents, tls=tls)
    sign_key, verify_key = out / "world-sign.key", out / "world-sign.pub"
    private, public = attest.new_key_pair()
    write_private(sign_key, private)
    verify_key.write_bytes(public)
    return SecureFiles(out, configs, out / "ca.pem", sign_key, verify_key)


def _is_ip(host: str) -> bool:
    try:
        ipaddress.ip_address(host)
    except ValueError:
        return False
    return True
