"""``telemap demo --secure [DIR]``: which certificates, checked before anything starts.

A ``telemap certs`` directory (``--secure DIR`` or ``$TELEMAP_SECURE``) is checked whole —
every file each role reads, keys matching their certificates, certificates signed by the
set's CA, the router's valid for the loopback address — or, with a bare ``--secure``, a
throw-away set is made in the run's private folder (mode 0700, files 0600) and removed at
the end.
"""

from __future__ import annotations

import argparse
import contextlib
import ssl
from dataclasses import dataclass
from pathlib import Path

from telemap.cli.processes import HOST
from telemap.errors import ConfigError

__all__ = ["PRIVATE", "THROW_AWAY", "Secured", "check_secured", "make_throw_away",
           "remove_throw_away", "secured_from_args", "tls_context"]  # fmt: skip

THROW_AWAY = "throw-away"
"""The origin of a set the demo makes itself: a bare ``--secure`` (no DIR, which argparse
gives as ``True``, a const it does not pass to ``type``) without ``$TELEMAP_SECURE``."""
PRIVATE = "private"
"""The run's folder for a throw-away set of certificates (removed at the end)."""
SITE_ROLES = ("local", "remote")


@dataclass(frozen=True)
class Secured:
    """How a secured demo runs.

    Attributes:
        directory: The ``telemap certs`` directory; None: a throw-away set, made at start.
        origin: Where it comes from: ``--secure``, ``$TELEMAP_SECURE`` or ``throw-away``.
        mtls: The router asks every site for a certificate signed by the CA.
    """

    directory: Path | None
    origin: str
    mtls: bool


def secured_from_args(args: argparse.Namespace) -> Secured | None:
    """``--secure DIR``, a bare ``--secure`` or ``$TELEMAP_SECURE``; None: plain TCP.

    Raises:
        ConfigError: ``--no-mtls`` without security.
    """
    from telemap.protocol.security import ENV_DIR, secure_dir_from

    mtls = not args.no_mtls
    if isinstance(args.secure, Path):
        return Secured(args.secure, "--secure", mtls)
    env = secure_dir_from(None)
    if env is not None:
        return Secured(env, f"${ENV_DIR}", mtls)
    if args.secure is True:
        return Secured(None, THROW_AWAY, mtls)
    if args.no_mtls:
        raise ConfigError("--no-mtls: only with --secure (without it the demo runs plain TCP)")
    return None


def check_secured(secured: Secured, session: str) -> None:
    """The secure directory holds every file the router and both sites read, and they fit.

    Each role's key belongs to its certificate, every certificate is signed by ``ca.pem``
    and the router's is valid for :data:`HOST`; each site has its own password file (the
    demo runs both sites, so one ``$TELEMAP_PASSWORD`` cannot serve, and it is not passed
    on). For a throw-away set: the package that makes it is installed.

    Raises:
        ConfigError, ProtocolError: One line naming ``--secure`` and the directory.
    """
    from telemap.protocol.security import FILES, Security

    if secured.directory is None:
        try:
            import cryptography  # noqa: F401
        except ImportError:
            raise ConfigError(
                "--secure: a throw-away set needs the cryptography package (pip install "
                "'telemap[secure]'), or give --secure DIR"
            ) from None
        return
    directory = secured.directory
    Security(directory, "router", session=session, mtls=secured.mtls)
    option = f"--secure {str(directory)!r}"
    for site in SITE_ROLES:
        Security(directory, site)
        if not (directory / FILES[f"{site}_password"]).is_file():
            raise ConfigError(
                f"{option} has no {FILES[f'{site}_password']} (the demo runs both sites, "
                "each with its own password file; $TELEMAP_PASSWORD is not passed on)"
            )
    for role in ("router", *SITE_ROLES):
        try:
            tls_context(directory, role)
        except (OSError, ssl.SSLError) as exc:
            raise ConfigError(
                f"{option}: {role}.pem, {role}.key and ca.pem do not load together ({exc})"
            ) from None
    _check_certificates(directory, option)


def _check_certificates(directory: Path, option: str) -> None:
    """Every certificate is signed by ``ca.pem``; the router's is valid for :data:`HOST`.

    Needs the cryptography package; without it zenoh checks the same at connect time.
    """
    import ipaddress

    try:
        from cryptography import x509
    except ImportError:
        return
    ca = x509.load_pem_x509_certificate((directory / "ca.pem").read_bytes())
    for role in ("router", *SITE_ROLES):
        cert = x509.load_pem_x509_certificate((directory / f"{role}.pem").read_bytes())
        try:
            cert.verify_directly_issued_by(ca)
        except Exception:  # ValueError, TypeError, InvalidSignature: all mean "not by ca.pem"
            raise ConfigError(f"{option}: {role}.pem is not signed by its ca.pem") from None
        if role == "router":
            try:
                san = cert.extensions.get_extension_for_class(x509.SubjectAlternativeName)
                ips = san.value.get_values_for_type(x509.IPAddress)
            except x509.ExtensionNotFound:
                ips = []
            if ipaddress.ip_address(HOST) not in ips:
                raise ConfigError(
                    f"{option}: router.pem is not valid for {HOST}, where the demo's router "
                    "listens (telemap certs DIR makes one that is)"
                )


def tls_context(directory: Path, role: str) -> ssl.SSLContext:
    """A TLS client context trusting ``ca.pem`` and presenting ``<role>.pem``.

    Raises:
        OSError, ssl.SSLError: A file is missing, unreadable or does not fit.
    """
    ctx = ssl.create_default_context(cafile=str(directory / "ca.pem"))
    ctx.load_cert_chain(directory / f"{role}.pem", directory / f"{role}.key")
    return ctx


def make_throw_away(directory: Path) -> list[Path]:
    """Write a throw-away ``telemap certs`` set into ``directory`` (mode 0700, files 0600).

    Returns:
        The files written (to remove at the end).

    Raises:
        ConfigError: The directory cannot be made or written.
    """
    from telemap.cli.certs import make

    try:
        directory.mkdir(mode=0o700, exist_ok=True)
        directory.chmod(0o700)  # whatever the umask, or an older folder's mode
        written = make(directory, [], force=True)
        for path in written:
            path.chmod(0o600)
    except OSError as exc:
        raise ConfigError(
            f"--secure: cannot write a throw-away set to {str(directory)!r} ({exc.strerror})"
        ) from None
    return written


def remove_throw_away(directory: Path, written: list[Path]) -> None:
    """Remove the throw-away set's files, and its folder if nothing else is in it."""
    for path in written:
        path.unlink(missing_ok=True)
    with contextlib.suppress(OSError):  # not empty: someone else's files stay
        directory.rmdir()
