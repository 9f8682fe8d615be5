"""The package's public names resolve, lazily."""

from __future__ import annotations

import subprocess
import sys

import pytest


def test_every_public_name_resolves() -> None:
    from telemap import robot

    for name in robot.__all__:
        assert getattr(robot, name) is not None
    with pytest.raises(AttributeError, match="no attribute 'Nope'"):
        robot.Nope  # noqa: B018


def test_import_is_lazy() -> None:
    code = "import telemap.robot, sys; print('mujoco' in sys.modules, 'pinocchio' in sys.modules)"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.split() == ["False", "False"]
