"""Whether the impedance law runs in C (``telemap.robot._native``) or in pure Python.

``robot/_native.c`` is the impedance law of :mod:`telemap.robot.law` and nothing else; only
:func:`telemap.robot.law.impedance_law` and :class:`telemap.robot.ImpedanceController`
call it. It is built by ``pip install`` when a C compiler is present and is optional:
without it the law falls back to the pure-Python reference, which gives the same numbers
(``tests/test_robot_native.py``) at about 20x the cost. Set ``TELEMAP_NATIVE=0`` to force
the Python law (to compare, or to step through the law with a Python debugger).

Attributes:
    ext: The extension module, or None when it is not built or disabled.
    BACKEND: ``"c"`` or ``"python"``, for logs and benchmark reports.
    REASON: Why the Python law is used ("" when the extension is in use).
"""

from __future__ import annotations

import os
from types import ModuleType

__all__ = ["BACKEND", "REASON", "ext"]


def _load() -> tuple[ModuleType | None, str]:
    if os.environ.get("TELEMAP_NATIVE", "1").strip() == "0":
        return None, "disabled by TELEMAP_NATIVE=0"
    try:
        from telemap.robot import _native
    except ImportError as exc:  # not built: no compiler at install time, or a source tree
        return None, f"telemap.robot._native is not built ({exc})"
    return _native, ""


ext, REASON = _load()
BACKEND = "c" if ext is not None else "python"
