"""A lockstep site's tick sends its frame before its physics step, and closes each tick once.

At 0 ms the two sites wait for each other's frame every tick; a site's state is the one it
read at the tick's start, so its frame leaves as soon as the torques are written and the
peer's next tick overlaps this one's physics step (``SiteCore.tick``). The two sites are
the real ``LocalSite`` and ``RemoteSite`` (real MuJoCo arms, real Zenoh sessions on
loopback, lockstep links), each run by its own thread with a :class:`LockstepClock`, as
the loop does.
"""

from __future__ import annotations

import contextlib
import threading
from collections.abc import Iterator
from typing import Any

from site_procs import free_port

from telemap.cli.runner import site_in_process
from telemap.core.clock import LockstepClock

TICKS = 600


@contextlib.contextmanager
def _site(site: str, endpoint: str, session: str, *, listen: bool) -> Iterator[Any]:
    where = ["--listen", endpoint] if listen else ["--connect", endpoint]
    argv = [site, "--mode", "peer", *where, "--session", session, "--no-record",
            "--clock", "lockstep", "--latency", "0ms"]  # fmt: skip
    with site_in_process(argv) as core:
        yield core


def _drive(core: Any, seen: list[tuple[int, int]], errors: list[BaseException]) -> None:
    try:
        clock = LockstepClock(core.link)
        assert clock.start(10.0)
        ls = core.link.lockstep
        step = core.robot.step

        def step_after_the_frame() -> None:  # what the frame had closed when the step runs
            seen.append((clock.tick, ls.tick))
            step()

        core.robot.step = step_after_the_frame
        for _ in range(TICKS):
            core.tick(clock.now_ns())
            clock.wait()
        core.link.end_tick(last=True)
    except BaseException as exc:  # reported by the test's thread
        errors.append(exc)


def test_a_lockstep_tick_sends_its_frame_before_its_physics_step() -> None:
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    session = f"order{free_port()}"
    with (
        _site("remote", endpoint, session, listen=True) as remote,
        _site("local", endpoint, session, listen=False) as local,
    ):
        seen: dict[str, list[tuple[int, int]]] = {"local": [], "remote": []}
        errors: list[BaseException] = []
        threads = [
            threading.Thread(target=_drive, args=(s, seen[s.site], errors), daemon=True)
            for s in (local, remote)
        ]
        for t in threads:
            t.start()
        for t in threads:
            t.join(120.0)
        assert not errors, errors
        assert not any(t.is_alive() for t in threads)
        for site in ("local", "remote"):
            # at tick k the step ran once tick k was closed (its frame sent: 0 ms, a frame a
            # tick), and every tick was closed once: the clock did not close it again
            assert seen[site] == [(k, k + 1) for k in range(TICKS)], site
        assert local.link.lockstep.peer_tick >= TICKS - 1
        assert remote.link.lockstep.peer_tick >= TICKS - 1
        assert all(s.engagement.coupled for s in (local, remote))  # they ran as a pair
