"""Whether this process can open a window: the one check both viewers use."""

from __future__ import annotations

import os


def has_display() -> bool:
    """True when a graphical display is configured (X11 ``DISPLAY`` or ``WAYLAND_DISPLAY``)."""
    return bool(os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY"))
