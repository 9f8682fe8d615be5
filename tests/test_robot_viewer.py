"""The viewer is never opened without a display (GLFW would kill the process)."""

from __future__ import annotations

import pytest

from telemap.robot.errors import RobotError
from telemap.robot.scene import load_scenario
from telemap.robot.viewer import ViewerWindow, display_available, run_interactive
from telemap.robot.world import SimulatedWorkspace


def test_display_detection(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.delenv("DISPLAY", raising=False)
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)
    assert not display_available()
    monkeypatch.setenv("WAYLAND_DISPLAY", "wayland-0")
    assert display_available()


def test_no_display_is_a_clear_error_not_a_crash(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.delenv("DISPLAY", raising=False)
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)
    sim = SimulatedWorkspace(load_scenario("valves-c1").local)
    with pytest.raises(RobotError, match="no display"):
        ViewerWindow(sim)
    with pytest.raises(RobotError, match="virtual operator"):
        run_interactive(sim, duration_s=0.1)
