"""TLS for the rig link across hosts: a private certificate authority and the router's
certificate (``jumbo certs``), or the site's own.

The router listens on ``tls/<host>:<port>`` with its certificate and key; every client (the
server, each controller) checks it against the authority's certificate (``ca.pem``) and the
name it connects to, so a host in between can neither read nor pose as the router. Identity
stays with Zenoh's user/password (:mod:`controller.zenoh_access`), sent inside the TLS link.
Keys are EC P-256, files mode 0600; certificates last ``days``.
"""

from __future__ import annotations

import datetime as dt
import ipaddress
import os
from collections.abc import Iterable
from dataclasses import dataclass
from pathlib import Path

from cryptography import x509
from cryptography.hazmat.primitives import hashes, serialization
from cryptography.hazmat.primitives.asymmetric import ec
from cryptography.x509.oid import ExtendedKeyUsageOID, NameOID


@dataclass(frozen=True)
class Certs:
    folder: Path

    @property
    def ca(self) -> Path:
        return self.folder / "ca.pem"

    @property
    def certificate(self) -> Path:
        return self.folder / "router.pem"

    @property
    def private_key(self) -> Path:
        return self.folder / "router.key"


def _name(common_name: str) -> x509.Name:
    return x509.Name([x509.NameAttribute(NameOID.COMMON_NAME, common_name)])


def _san(host: str) -> x509.GeneralName:
    try:
        return x509.IPAddress(ipaddress.ip_address(host))
    except ValueError:
        return x509.DNSName(host)


def _write(path: Path, data: bytes, private: bool) -> None:
    mode = 0o600 if private else 0o644
    fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, mode)
    with os.fdopen(fd, "wb") as f:
        f.write(data)
    os.chmod(path, mode)  # a file that was there keeps its mode through open()


def _pem_key(key: ec.EllipticCurvePrivateKey) -> bytes:
    return key.private_bytes(
        serialization.Encoding.PEM,
        serialization.PrivateFormat.PKCS8,
        serialization.NoEncryption(),
    )


def make_certs(folder: Path, hosts: Iterable[str], days: int = 825) -> Certs:
    """A new authority and a router certificate for ``hosts`` (names or IP addresses)."""
    names = list(dict.fromkeys(hosts))
    if not names:
        raise ValueError("a router certificate needs at least one host name or address")
    folder.mkdir(parents=True, exist_ok=True)
    now = dt.datetime.now(dt.UTC) - dt.timedelta(minutes=5)
    ca_key = ec.generate_private_key(ec.SECP256R1())
    ca = (
        x509.CertificateBuilder()
        .subject_name(_name("Jumbo Console rig-link authority"))
        .issuer_name(_name("Jumbo Console rig-link authority"))
        .public_key(ca_key.public_key())
        .serial_number(x509.random_serial_number())
        .not_valid_before(now)
        .not_valid_after(now + dt.timedelta(days=days))
        .add_extension(x509.BasicConstraints(ca=True, path_length=0), critical=True)
        .add_extension(
            x509.KeyUsage(False, False, False, False, False, True, True, False, False),
            critical=True,
        )
        .sign(ca_key, hashes.SHA256())
    )
    key = ec.generate_private_key(ec.SECP256R1())
    cert = (
        x509.CertificateBuilder()
        .subject_name(_name(names[0]))
        .issuer_name(ca.subject)
        .public_key(key.public_key())
        .serial_number(x509.random_serial_number())
        .not_valid_before(now)
        .not_valid_after(now + dt.timedelta(days=days))
        .add_extension(x509.SubjectAlternativeName([_san(h) for h in names]), critical=False)
        .add_extension(x509.BasicConstraints(ca=False, path_length=None), critical=True)
        .add_extension(x509.ExtendedKeyUsage([ExtendedKeyUsageOID.SERVER_AUTH]), critical=False)
        .sign(ca_key, hashes.SHA256())
    )
    certs = Certs(folder)
    _write(certs.ca, ca.public_bytes(serialization.Encoding.PEM), private=False)
    _write(certs.certificate, cert.public_bytes(serialization.Encoding.PEM), private=False)
    _write(certs.private_key, _pem_key(key), private=True)
    # the authority's key is not kept: a new router certificate means a new authority
    return certs


def ensure_certs(folder: Path, hosts: Iterable[str]) -> Certs:
    certs = Certs(folder)
    if certs.ca.exists() and certs.certificate.exists() and certs.private_key.exists():
        return certs
    return make_certs(folder, hosts)
