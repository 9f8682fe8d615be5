"""Errors raised by the robot package (all derive from :class:`telemap.errors.TelemapError`)."""

from __future__ import annotations

from telemap.errors import ConfigError, TelemapError

__all__ = ["RobotError", "SceneError"]


class RobotError(TelemapError):
    """A robot model, controller, backend or simulation was given invalid input."""


class SceneError(RobotError, ConfigError):
    """A scene file or scenario definition is invalid (the message names file, key, value)."""
