"""``telemap certs DIR``: throw-away certificates and passwords for a secured deployment.

Writes, for tests and first deployments (make your own CA for production):

- ``ca.pem`` / ``ca.key``: a certificate authority (keep ``ca.key`` off the hosts; no
  process reads it);
- ``router.pem`` / ``router.key``: the router's TLS server certificate, valid for
  ``localhost``, ``127.0.0.1``, ``router`` (the compose service) and every ``--host``;
- ``local.pem`` / ``local.key``, ``remote.pem`` / ``remote.key``: the sites' client
  certificates (common names ``local`` and ``remote``) for mutual TLS;
- ``local.password``, ``remote.password``: each site's password (random), and ``users.txt``,
  the router's dictionary of ``user:password`` lines.

Keys and passwords are written mode 0600. Copy to each host only what its role reads:
the router ``ca.pem router.* users.txt``, a site ``ca.pem <site>.* <site>.password``.
"""

from __future__ import annotations

import argparse
import datetime
import ipaddress
import os
import secrets
from pathlib import Path
from typing import TYPE_CHECKING

from telemap.errors import ConfigError

DEFAULT_HOSTS = ("localhost", "127.0.0.1", "router")
VALID_DAYS = 365

if TYPE_CHECKING:
    from cryptography import x509


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Options of ``telemap certs``."""
    parser.add_argument("directory", type=Path, metavar="DIR", help="where the files go")
    parser.add_argument(
        "--host", action="append", default=[], metavar="NAME",
        help="another DNS name or IP address of the router (repeatable; "
        f"always: {', '.join(DEFAULT_HOSTS)})",
    )  # fmt: skip
    parser.add_argument("--force", action="store_true", help="overwrite an existing set")


def _write(path: Path, data: bytes, private: bool) -> None:
    fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o600 if private else 0o644)
    with os.fdopen(fd, "wb") as f:
        f.write(data)


def _san(hosts: list[str]) -> list[x509.GeneralName]:
    from cryptography import x509

    names: list[x509.GeneralName] = []
    for host in hosts:
        try:
            names.append(x509.IPAddress(ipaddress.ip_address(host)))
        except ValueError:
            names.append(x509.DNSName(host))
    return names


def make(directory: Path, hosts: list[str], force: bool = False) -> list[Path]:
    """Write the CA, router and site certificates and the passwords into ``directory``.

    Returns:
        The files written.

    Raises:
        ConfigError: ``directory`` already holds a set (and not ``force``), is a file or
            cannot be created or written, or a host name is empty.
    """
    try:
        from cryptography import x509
    except ImportError:
        raise ConfigError(
            "telemap certs needs the cryptography package: pip install 'telemap[secure]'"
        ) from None
    from cryptography.hazmat.primitives import hashes, serialization
    from cryptography.hazmat.primitives.asymmetric import ec
    from cryptography.x509.oid import ExtendedKeyUsageOID, NameOID

    for host in hosts:
        if not host or "/" in host or " " in host:
            raise ConfigError(f"--host {host!r}: give a DNS name or an IP address")
    shown = f"DIR {str(directory)!r}"
    if directory.exists() and not directory.is_dir():
        raise ConfigError(f"{shown}: exists and is not a directory")
    if (directory / "ca.pem").exists() and not force:
        raise ConfigError(f"{directory}/ca.pem exists; use --force to make a new set")
    try:
        directory.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise ConfigError(f"{shown}: cannot create the directory ({exc.strerror})") from None
    now = datetime.datetime.now(datetime.timezone.utc)
    start, end = now - datetime.timedelta(days=1), now + datetime.timedelta(days=VALID_DAYS)
    pem = serialization.Encoding.PEM
    written: list[Path] = []

    def save(name: str, data: bytes, private: bool = False) -> None:
        try:
            _write(directory / name, data, private)
        except OSError as exc:
            raise ConfigError(f"{shown}: cannot write {name} ({exc.strerror})") from None
        written.append(directory / name)

    def save_key(name: str, key: ec.EllipticCurvePrivateKey) -> None:
        save(name, key.private_bytes(
            pem, serialization.PrivateFormat.PKCS8, serialization.NoEncryption()
        ), private=True)  # fmt: skip

    ca_key = ec.generate_private_key(ec.SECP256R1())
    ca_name = x509.Name([x509.NameAttribute(NameOID.COMMON_NAME, "telemap throw-away CA")])
    ca = (
        x509.CertificateBuilder()
        .subject_name(ca_name).issuer_name(ca_name).public_key(ca_key.public_key())
        .serial_number(x509.random_serial_number()).not_valid_before(start).not_valid_after(end)
        .add_extension(x509.BasicConstraints(ca=True, path_length=0), critical=True)
        .add_extension(x509.KeyUsage(
            digital_signature=True, key_cert_sign=True, crl_sign=True, content_commitment=False,
            key_encipherment=False, data_encipherment=False, key_agreement=False,
            encipher_only=False, decipher_only=False), critical=True)
        .add_extension(x509.SubjectKeyIdentifier.from_public_key(ca_key.public_key()), False)
        .sign(ca_key, hashes.SHA256())
    )  # fmt: skip
    save("ca.pem", ca.public_bytes(pem))
    save_key("ca.key", ca_key)
    router_hosts = list(dict.fromkeys([*DEFAULT_HOSTS, *hosts]))
    for role, usage, names in (
        ("router", ExtendedKeyUsageOID.SERVER_AUTH, router_hosts),
        ("local", ExtendedKeyUsageOID.CLIENT_AUTH, ["local"]),
        ("remote", ExtendedKeyUsageOID.CLIENT_AUTH, ["remote"]),
    ):
        key = ec.generate_private_key(ec.SECP256R1())
        cert = (
            x509.CertificateBuilder()
            .subject_name(x509.Name([x509.NameAttribute(NameOID.COMMON_NAME, role)]))
            .issuer_name(ca_name).public_key(key.public_key())
            .serial_number(x509.random_serial_number())
            .not_valid_before(start).not_valid_after(end)
            .add_extension(x509.BasicConstraints(ca=False, path_length=None), critical=True)
            .add_extension(x509.ExtendedKeyUsage([usage]), critical=False)
            .add_extension(x509.SubjectAlternativeName(_san(names)), critical=False)
            .add_extension(
                x509.AuthorityKeyIdentifier.from_issuer_public_key(ca_key.public_key()), False
            )
            .sign(ca_key, hashes.SHA256())
        )  # fmt: skip
        save(f"{role}.pem", cert.public_bytes(pem))
        save_key(f"{role}.key", key)
    users = []
    for role in ("router", "local", "remote"):
        password = secrets.token_urlsafe(24)
        save(f"{role}.password", (password + "\n").encode(), private=True)
        if role != "router":
            users.append(f"{role}:{password}")
    save("users.txt", ("\n".join(users) + "\n").encode(), private=True)
    return written


def run(args: argparse.Namespace) -> int:
    """Write the set; prints the directory and what each host needs."""
    make(args.directory, list(args.host), force=args.force)
    print(
        f"telemap certs: wrote CA, router and site certificates and passwords to {args.directory}"
    )
    print("  router host: ca.pem router.pem router.key users.txt")
    print("  each site:   ca.pem <site>.pem <site>.key <site>.password")
    return 0
