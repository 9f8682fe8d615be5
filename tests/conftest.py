"""Fixtures shared by the test modules."""

from __future__ import annotations

from collections.abc import Iterator

import pytest
import zenoh
from protocol_peer import free_port

from telemap.protocol import SessionConfig, open_session


@pytest.fixture
def sessions() -> Iterator[tuple[zenoh.Session, zenoh.Session]]:
    """Two Zenoh sessions joined over an explicit loopback endpoint (scouting off)."""
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    with (
        open_session(SessionConfig(listen=(endpoint,))) as a,
        open_session(SessionConfig(connect=(endpoint,))) as b,
    ):
        yield a, b
