"""The TLS files a deployment gives (`--ca`, `--cert`, `--key`): readable,
parsed (with the `cryptography` package if installed, else the `openssl`
command), valid now and not soon expiring, the key matching the certificate,
the certificate signed by the CA, the key readable by its owner only
(docs/deployment.md, "Doctor").
"""

from __future__ import annotations

import shutil
import stat
import subprocess
from dataclasses import dataclass
from datetime import UTC, datetime, timedelta
from pathlib import Path

from zswarm.doctor.report import Check, fail, ok, skip, warn


@dataclass(frozen=True)
class Cert:
    subject: str
    issuer: str
    not_before: datetime
    not_after: datetime
    is_ca: bool
    public_key: bytes  # a canonical form, compared with a key's


class TlsError(ValueError):
    """A file that cannot be read or parsed, in words."""


def _read(path: Path, what: str) -> bytes:
    try:
        return path.read_bytes()
    except FileNotFoundError:
        raise TlsError(f"{what} {path} does not exist") from None
    except PermissionError:
        raise TlsError(f"{what} {path} is not readable by this user") from None
    except OSError as exc:
        raise TlsError(f"{what} {path} cannot be read: {exc.strerror}") from None


class CryptographyTls:
    """Certificates and keys read with the `cryptography` package."""

    name = "cryptography"

    def cert(self, path: Path) -> Cert:
        from cryptography import x509
        from cryptography.hazmat.primitives import serialization

        data = _read(path, "certificate")
        try:
            c = x509.load_pem_x509_certificate(data)
        except ValueError:
            raise TlsError(f"{path} is not a PEM certificate") from None
        try:
            is_ca = bool(c.extensions.get_extension_for_class(x509.BasicConstraints).value.ca)
        except x509.ExtensionNotFound:
            is_ca = False
        pub = c.public_key().public_bytes(
            serialization.Encoding.DER, serialization.PublicFormat.SubjectPublicKeyInfo
        )
        return Cert(c.subject.rfc4514_string(), c.issuer.rfc4514_string(), c.not_valid_before_utc,
                    c.not_valid_after_utc, is_ca, pub)  # fmt: skip

    def key(self, path: Path) -> bytes:
        from cryptography.hazmat.primitives import serialization

        data = _read(path, "private key")
        try:
            k = serialization.load_pem_private_key(data, password=None)
        except TypeError:
            raise TlsError(f"{path} is encrypted with a passphrase: Zenoh cannot use it") from None
        except ValueError:
            raise TlsError(f"{path} is not a PEM private key") from None
        return k.public_key().public_bytes(
            serialization.Encoding.DER, serialization.PublicFormat.SubjectPublicKeyInfo
        )

    def signed_by(self, cert: Path, ca: Path) -> bool:
        from cryptography import x509

        c = x509.load_pem_x509_certificate(_read(cert, "certificate"))
        authority = x509.load_pem_x509_certificate(_read(ca, "CA certificate"))
        try:
            c.verify_directly_issued_by(authority)
        except Exception:  # a wrong issuer name, a bad signature, an unsupported key
            return False
        return True


class OpensslTls:
    """Certificates and keys read with the `openssl` command."""

    name = "openssl"

    def __init__(self) -> None:
        exe = shutil.which("openssl")
        if exe is None:
            raise TlsError("neither the cryptography package nor the openssl command is installed")
        self.exe = exe

    def _run(self, *args: str) -> subprocess.CompletedProcess[str]:
        return subprocess.run([self.exe, *args], capture_output=True, text=True, timeout=20, check=False)

    def cert(self, path: Path) -> Cert:
        _read(path, "certificate")
        r = self._run("x509", "-in", str(path), "-noout", "-subject", "-issuer", "-startdate", "-enddate",
                      "-nameopt", "RFC2253")  # fmt: skip
        if r.returncode != 0:
            raise TlsError(f"{path} is not a PEM certificate")
        fields = dict(line.split("=", 1) for line in r.stdout.splitlines() if "=" in line)
        ext = self._run("x509", "-in", str(path), "-noout", "-ext", "basicConstraints")
        pub = self._run("x509", "-in", str(path), "-noout", "-pubkey")

        def when(text: str) -> datetime:
            return datetime.strptime(text.strip(), "%b %d %H:%M:%S %Y %Z").replace(tzinfo=UTC)

        return Cert(fields["subject"].strip(), fields["issuer"].strip(), when(fields["notBefore"]),
                    when(fields["notAfter"]), "CA:TRUE" in ext.stdout, pub.stdout.encode())  # fmt: skip

    def key(self, path: Path) -> bytes:
        _read(path, "private key")
        r = self._run("pkey", "-in", str(path), "-pubout", "-passin", "pass:")
        if r.returncode != 0:
            words = (
                "is encrypted with a passphrase"
                if "decrypt" in r.stderr.lower()
                else "is not a PEM private key"
            )
            raise TlsError(f"{path} {words}")
        return r.stdout.encode()

    def signed_by(self, cert: Path, ca: Path) -> bool:
        r = self._run("verify", "-no_check_time", "-partial_chain", "-CAfile", str(ca), str(cert))
        return r.returncode == 0


def tls_backend(prefer_openssl: bool = False) -> CryptographyTls | OpensslTls:
    if not prefer_openssl:
        try:
            import cryptography  # noqa: F401
        except ImportError:
            pass
        else:
            return CryptographyTls()
    return OpensslTls()


def _validity(name: str, c: Cert, now: datetime, warn_days: int) -> Check:
    if now < c.not_before:
        return fail(name, f"not valid before {c.not_before:%Y-%m-%d %H:%M} UTC (is this host's clock right?)")
    if now >= c.not_after:
        return fail(name, f"expired on {c.not_after:%Y-%m-%d %H:%M} UTC: make a new one")
    if c.not_after - now < timedelta(days=warn_days):
        return warn(name, f"expires on {c.not_after:%Y-%m-%d} UTC, in {(c.not_after - now).days} days")
    return ok(name, f"{c.subject}, valid until {c.not_after:%Y-%m-%d} UTC")


def check_tls(ca: Path | None, cert: Path | None, key: Path | None, *, now: datetime | None = None,
              warn_days: int = 30, prefer_openssl: bool = False) -> list[Check]:  # fmt: skip
    """The checks of the TLS files given (none given: one SKIP)."""
    if ca is None and cert is None and key is None:
        return [skip("tls", "no --ca, --cert or --key given")]
    try:
        tls = tls_backend(prefer_openssl)
    except TlsError as exc:
        return [fail("tls", str(exc))]
    now = now or datetime.now(UTC)
    out: list[Check] = []
    certs: dict[str, Cert] = {}
    for name, path in (("tls ca", ca), ("tls cert", cert)):
        if path is None:
            continue
        try:
            c = certs[name] = tls.cert(path)
        except TlsError as exc:
            out.append(fail(name, str(exc)))
            continue
        out.append(_validity(name, c, now, warn_days))
        if name == "tls ca" and not c.is_ca:
            out.append(fail(name, f"{path} is not a certificate authority (no CA:TRUE basic constraint)"))
    if cert is not None and ca is not None and "tls cert" in certs and "tls ca" in certs:
        if tls.signed_by(cert, ca):
            out.append(ok("tls chain", f"{cert.name} is signed by the CA {certs['tls ca'].subject}"))
        else:
            issuer, authority = certs["tls cert"].issuer, certs["tls ca"].subject
            out.append(fail("tls chain", f"{cert.name} is not signed by the CA in {ca}: its issuer is "
                                         f"{issuer}, the CA is {authority}"))  # fmt: skip
    if key is not None:
        try:
            pub = tls.key(key)
        except TlsError as exc:
            out.append(fail("tls key", str(exc)))
        else:
            mode = stat.S_IMODE(key.stat().st_mode)
            if mode & 0o077:
                out.append(warn("tls key", f"{key} is readable by others (mode {mode:04o}): chmod 600 it"))
            if "tls cert" in certs:
                if pub == certs["tls cert"].public_key:
                    out.append(
                        ok("tls key", f"{key.name} matches the certificate {cert.name if cert else ''}")
                    )
                else:
                    out.append(fail("tls key", f"{key} is not the key of the certificate {cert}: "
                                               "they were not made together"))  # fmt: skip
            elif not mode & 0o077:
                out.append(ok("tls key", f"{key.name} is a private key readable by its owner only"))
    return out
