"""A robot that stops by itself (a real Franka's reflex) holds its site, and the peer too.

The two sites are the real ``LocalSite`` and ``RemoteSite`` built as ``telemap local`` and
``telemap remote`` build them (real MuJoCo arms, real Zenoh sessions on loopback with
scouting off), ticked in turn in this process. The one stand-in: the remote's simulated
arm gets the ``fault`` attribute a Franka backend has, set as a reflex would set it.
"""

from __future__ import annotations

import contextlib
import time
from collections.abc import Iterator
from typing import Any

from site_procs import free_port

from telemap.cli.runner import site_in_process
from telemap.core.safety import Phase


@contextlib.contextmanager
def _site(
    site: str, endpoint: str, session: str, *, listen: bool, can_fault: bool = False
) -> Iterator[Any]:
    where = ["--listen", endpoint] if listen else ["--connect", endpoint]
    argv = [site, "--mode", "peer", *where, "--session", session, "--no-record"]

    def give_fault(sim: Any) -> None:
        sim.fault = None  # what a Franka backend has: None while torque control runs

    with site_in_process(argv, give_fault if can_fault else None) as core:
        yield core


def _run(sites: tuple[Any, Any], until: Any, max_ticks: int) -> None:
    """Tick both sites in turn at about 1 kHz until ``until()`` or ``max_ticks``."""
    for _ in range(max_ticks):
        for s in sites:
            s.tick(time.monotonic_ns())
        if until():
            return
        time.sleep(5e-4)


def test_a_faulted_robot_holds_its_site_and_the_peer_follows() -> None:
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    session = f"fault{free_port()}"
    with (
        _site("remote", endpoint, session, listen=True, can_fault=True) as remote,
        _site("local", endpoint, session, listen=False) as local,
    ):
        both = (local, remote)
        _run(both, lambda: all(s.engagement.phase is Phase.ENGAGED for s in both), 20000)
        assert [s.engagement.phase for s in both] == [Phase.ENGAGED, Phase.ENGAGED]

        remote.robot.fault = "ControlException: cartesian_reflex"
        _run(both, lambda: local.engagement.phase is Phase.HOLDING, 5000)
        assert remote.engagement.phase is Phase.WAITING  # not coupled, not ready
        assert remote.engagement.ready is False
        assert local.engagement.phase is Phase.HOLDING
        assert local.engagement.hold_reasons["peer_not_ready"] >= 1

        remote.robot.fault = None  # the operator's recovery command succeeded
        _run(both, lambda: all(s.engagement.phase is Phase.ENGAGED for s in both), 20000)
        assert [s.engagement.phase for s in both] == [Phase.ENGAGED, Phase.ENGAGED]
