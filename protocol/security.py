"""A secured deployment: the Zenoh config pieces for TLS, user/password and access control.

Access control lives in the zenoh library itself, so the router that ``telemap router``
opens in Python enforces it. :class:`Security` reads a directory written by ``telemap certs``
(see :data:`FILES`) for one role (``router``, ``local`` or ``remote``) and
:meth:`Security.apply` puts into a ``zenoh.Config``:

1. TLS: the CA every side trusts, the router's listening certificate, each site's client
   certificate (mutual TLS: the router asks for it unless ``mtls=False``).
2. ``transport/auth/usrpwd``: each site logs in as its own name (``local``, ``remote``)
   with the password of ``<site>.password`` (or ``$TELEMAP_PASSWORD``); the router checks
   it against the dictionary file ``users.txt``.
3. On the router, ``access_control`` with ``default_permission: "deny"`` and one policy per
   site (:func:`access_control`). Notes from zenoh's config and its ACL tests that shape the
   rules: a subscriber declared on a wider key than its rule allows is denied; a publisher
   sends nothing unless the router may forward it the peer's subscriber (an *egress*
   ``declare_subscriber`` rule); peers with scouting on meet directly and bypass the router,
   so a secured site is a client with scouting off (:func:`check_site_endpoints`).

Secrets never come from the command line (process lists are readable): only ``--secure
DIR`` and, optionally, ``$TELEMAP_SECURE`` (the directory) and ``$TELEMAP_PASSWORD``.
"""

from __future__ import annotations

import json
import os
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

from telemap.protocol.errors import ProtocolError
from telemap.protocol.keys import validate_session_name
from telemap.protocol.messages import SITES

if TYPE_CHECKING:
    import zenoh

ROLES = ("router", *SITES)
ENV_DIR = "TELEMAP_SECURE"
ENV_PASSWORD = "TELEMAP_PASSWORD"
FILES = {
    "ca": "ca.pem",
    "users": "users.txt",
    **{f"{role}_cert": f"{role}.pem" for role in ROLES},
    **{f"{role}_key": f"{role}.key" for role in ROLES},
    **{f"{role}_password": f"{role}.password" for role in ROLES},
}
"""The files of a secure directory (``ca.key``, the CA's key, is written but never read)."""

_SITE_MESSAGES_OWN = ["put", "delete", "declare_subscriber", "liveliness_token"]
_SITE_MESSAGES_PEER = ["declare_subscriber", "declare_liveliness_subscriber", "liveliness_query"]
_EGRESS = ["put", "delete", "declare_subscriber", "liveliness_token", "reply"]


def access_control(session: str = "*") -> dict[str, Any]:
    """The router's ``access_control`` block: deny by default, one policy per site.

    Site ``s`` with peer ``p`` (keys under ``telemap/<session>/``), as the router sees it:

    - ingress (what ``s`` may send): put, declare a subscriber and a liveliness token on its
      own keys ``s/**``, and put on ``p/cmd`` (commands are keyed by their receiver);
      declare subscribers and liveliness subscribers and queries on ``p/**``.
    - egress (what the router may forward to ``s``): samples, subscribers and tokens on
      ``s/**`` and ``p/**``: ``p``'s samples and token, and ``p``'s subscribers on ``s``'s
      keys, without which ``s``'s publishers would send nothing.

    Nothing else passes: no other session (unless ``session`` is ``*``), no admin space, no
    other user.

    Args:
        session: The session name the sites use, or ``*`` for any session.
    """
    if session != "*":
        validate_session_name(session)
    rules: list[dict[str, Any]] = []
    policies: list[dict[str, Any]] = []
    subjects: list[dict[str, Any]] = []
    for site in SITES:
        peer = next(p for p in SITES if p != site)
        own, other = f"telemap/{session}/{site}", f"telemap/{session}/{peer}"
        rules += [
            {"id": f"{site}-own", "flows": ["ingress"], "permission": "allow",
             "messages": _SITE_MESSAGES_OWN, "key_exprs": [f"{own}/**"]},
            {"id": f"{site}-command-peer", "flows": ["ingress"], "permission": "allow",
             "messages": ["put"], "key_exprs": [f"{other}/cmd"]},
            {"id": f"{site}-hear-peer", "flows": ["ingress"], "permission": "allow",
             "messages": _SITE_MESSAGES_PEER, "key_exprs": [f"{other}/**"]},
            {"id": f"{site}-forward", "flows": ["egress"], "permission": "allow",
             "messages": _EGRESS, "key_exprs": [f"{own}/**", f"{other}/**"]},
        ]  # fmt: skip
        subjects.append({"id": f"{site}-user", "usernames": [site]})
        policies.append(
            {
                "id": f"{site}-policy",
                "rules": [f"{site}-own", f"{site}-command-peer", f"{site}-hear-peer",
                          f"{site}-forward"],
                "subjects": [f"{site}-user"],
            }
        )  # fmt: skip
    return {
        "enabled": True,
        "default_permission": "deny",
        "rules": rules,
        "subjects": subjects,
        "policies": policies,
    }


def check_site_endpoints(connect: tuple[str, ...], listen: tuple[str, ...], scouting: bool) -> None:
    """A secured site connects to a router over TLS only, listens on nothing, scouts not.

    Raises:
        ProtocolError: Naming the endpoint or option that would bypass the router.
    """
    if not connect:
        raise ProtocolError("value", "--secure needs --connect tls/ROUTER:PORT (a router)")
    for endpoint in connect:
        if not endpoint.startswith("tls/"):
            raise ProtocolError(
                "value", f"--secure connects over TLS only: {endpoint!r} is not tls/HOST:PORT"
            )
    if listen:
        raise ProtocolError("value", "--secure: a secured site listens on nothing (no --listen)")
    if scouting:
        raise ProtocolError(
            "value", "--secure: no --scouting (peers that meet directly bypass the router)"
        )


def secure_dir_from(value: Path | str | None) -> Path | None:
    """The secure directory: ``value`` (from ``--secure``), else ``$TELEMAP_SECURE``, else None."""
    if value is not None:
        return Path(value)
    env = os.environ.get(ENV_DIR)
    return Path(env) if env else None


@dataclass(frozen=True)
class Security:
    """The secured-deployment settings of one process, checked when built.

    Attributes:
        directory: A directory written by ``telemap certs``.
        role: ``"router"``, ``"local"`` or ``"remote"``.
        session: For the router: the session its access control allows (``*``: any).
        mtls: For the router: ask every client for a certificate signed by the CA.
    """

    directory: Path
    role: str
    session: str = "*"
    mtls: bool = True

    def __post_init__(self) -> None:
        if self.role not in ROLES:
            raise ProtocolError("value", f"security role {self.role!r} must be one of {ROLES}")
        directory = Path(self.directory)
        object.__setattr__(self, "directory", directory)
        if not directory.is_dir():
            raise ProtocolError(
                "value",
                f"--secure {str(directory)!r} is not a directory (make one: telemap certs DIR)",
            )
        needed = ["ca", f"{self.role}_cert", f"{self.role}_key"]
        needed += ["users"] if self.role == "router" else []
        needed += [] if self.role == "router" or os.environ.get(ENV_PASSWORD) else [
            f"{self.role}_password"
        ]  # fmt: skip
        for name in needed:
            if not (directory / FILES[name]).is_file():
                raise ProtocolError(
                    "value", f"--secure {str(directory)!r} has no {FILES[name]} (telemap certs DIR)"
                )
        if self.session != "*":
            validate_session_name(self.session)

    def file(self, name: str) -> str:
        """The absolute path of one of :data:`FILES`."""
        return str((self.directory / FILES[name]).resolve())

    def password(self) -> str:
        """This site's password: ``$TELEMAP_PASSWORD``, else ``<site>.password``."""
        env = os.environ.get(ENV_PASSWORD)
        if env:
            return env
        text = (self.directory / FILES[f"{self.role}_password"]).read_text().strip()
        if not text:
            raise ProtocolError("value", f"{self.file(f'{self.role}_password')} is empty")
        return text

    def pieces(self) -> dict[str, Any]:
        """The config pieces, as ``{json5 path: value}`` for ``zenoh.Config.insert_json5``."""
        tls: dict[str, Any] = {"root_ca_certificate": self.file("ca")}
        out: dict[str, Any] = {}
        if self.role == "router":
            tls |= {
                "listen_certificate": self.file("router_cert"),
                "listen_private_key": self.file("router_key"),
                "enable_mtls": self.mtls,
            }
            out["transport/auth/usrpwd"] = {"dictionary_file": self.file("users")}
            out["access_control"] = access_control(self.session)
        else:
            tls |= {
                "connect_certificate": self.file(f"{self.role}_cert"),
                "connect_private_key": self.file(f"{self.role}_key"),
                "enable_mtls": True,  # without it zenoh sends no client certificate
            }
            out["transport/auth/usrpwd"] = {"user": self.role, "password": self.password()}
        out["transport/link/tls"] = tls
        return out

    def apply(self, conf: zenoh.Config) -> None:
        """Insert :meth:`pieces` into ``conf``.

        Raises:
            ProtocolError: Zenoh refused a piece (the message names it, never the password).
        """
        import zenoh

        for path, value in self.pieces().items():
            try:
                conf.insert_json5(path, json.dumps(value))
            except zenoh.ZError as exc:
                raise ProtocolError("value", f"secure config {path!r} refused: {exc}") from None
