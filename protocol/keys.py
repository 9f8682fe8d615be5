"""Zenoh key expressions of telemap, with the quality of service of each, in one place.

All keys live under ``telemap/<session>/<site>/``; ``<session>`` namespaces one experiment
(so two demos on one router do not mix) and ``<site>`` is ``local`` or ``remote``.

=========================================  =============  ==============================
key                                        written by     QoS
=========================================  =============  ==============================
``telemap/<session>/<site>/state``         ``<site>``     latest value: express,
                                                          REAL_TIME priority, best
                                                          effort, congestion DROP
``telemap/<session>/<site>/objects``       ``<site>``     latest value: reliable,
                                                          DATA_HIGH priority, congestion
                                                          DROP (republished periodically)
``telemap/<session>/<site>/cmd``           anyone, *to*   every message: reliable,
                                           ``<site>``     INTERACTIVE_HIGH priority,
                                                          congestion BLOCK
``telemap/<session>/<site>/alive``         ``<site>``     liveliness token (presence)
=========================================  =============  ==============================

State and objects are keyed by their **sender**; commands by their **receiver**, so any
tool (the demo, a GUI) can command a site without being one.
"""

from __future__ import annotations

import re
from dataclasses import dataclass
from typing import Any

from telemap.protocol.errors import ProtocolError
from telemap.protocol.messages import SITES

_SESSION_NAME = re.compile(r"^[A-Za-z0-9_\-.]{1,64}$")


def validate_session_name(name: str) -> str:
    """Return ``name`` if it is a valid session namespace, else raise ProtocolError.

    A session name is 1..64 characters among letters, digits, ``_``, ``-`` and ``.``, so
    it is one chunk of a key expression with no wildcard (``*``, ``$``), ``/`` or ``?``.
    """
    if not isinstance(name, str) or not _SESSION_NAME.match(name):
        raise ProtocolError(
            "value",
            f"session name {name!r} must be 1-64 characters among letters, digits, '_', '-', '.'",
        )
    return name


def _check_site(site: str) -> str:
    if site not in SITES:
        raise ProtocolError("value", f"site {site!r} must be one of {list(SITES)}")
    return site


def state_key(session: str, site: str) -> str:
    """Key of ``site``'s end-effector state stream (written by ``site``)."""
    return f"telemap/{validate_session_name(session)}/{_check_site(site)}/state"


def objects_key(session: str, site: str) -> str:
    """Key of ``site``'s object set (written by ``site``)."""
    return f"telemap/{validate_session_name(session)}/{_check_site(site)}/objects"


def command_key(session: str, site: str) -> str:
    """Key of the commands addressed *to* ``site`` (written by its peer or any tool)."""
    return f"telemap/{validate_session_name(session)}/{_check_site(site)}/cmd"


def liveliness_key(session: str, site: str) -> str:
    """Key of ``site``'s liveliness token: present while its session is alive."""
    return f"telemap/{validate_session_name(session)}/{_check_site(site)}/alive"


@dataclass(frozen=True)
class QoS:
    """Quality of service of a publisher, as names of zenoh enum members.

    Kept as strings so that this module (and its readers) need not import zenoh;
    :meth:`publisher_options` turns them into the keyword arguments of
    ``Session.declare_publisher``.
    """

    express: bool
    priority: str
    reliability: str
    congestion_control: str

    def publisher_options(self) -> dict[str, Any]:
        """Keyword arguments for ``zenoh.Session.declare_publisher``."""
        import zenoh

        return {
            "express": self.express,
            "priority": getattr(zenoh.Priority, self.priority),
            "reliability": getattr(zenoh.Reliability, self.reliability),
            "congestion_control": getattr(zenoh.CongestionControl, self.congestion_control),
        }


STATE_QOS = QoS(
    express=True, priority="REAL_TIME", reliability="BEST_EFFORT", congestion_control="DROP"
)
"""State: a stale sample is worth nothing; send now, never queue, never block the loop."""

OBJECTS_QOS = QoS(
    express=False, priority="DATA_HIGH", reliability="RELIABLE", congestion_control="DROP"
)
"""Objects: low rate and republished, so never block; reliable to survive a lossy link."""

COMMAND_QOS = QoS(
    express=False,
    priority="INTERACTIVE_HIGH",
    reliability="RELIABLE",
    congestion_control="BLOCK",
)
"""Commands: every one counts (engage, stop), so reliable and blocking."""
