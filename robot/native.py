"""Which implementation of the per-tick kernels runs: the C extension or pure Python.

:mod:`telemap.robot._native` (``robot/_native.c``) is the impedance law of
:mod:`telemap.robot.law` and
the TCP-state packing of :meth:`telemap.robot.types.CartesianState.from_model` in C. It is built
by ``pip install`` when a C compiler is present and is optional: without it every caller
falls back to the pure-Python reference, which gives the same numbers (tested in
``tests/test_robot_native.py``) at about 20x the cost. Set ``TELEMAP_NATIVE=0`` to force the
Python path (to compare, or to debug the law with a Python debugger); it applies to
:mod:`telemap.protocol.native` too.

Attributes:
    ext: The extension module, or None when it is not built or disabled.
    BACKEND: ``"c"`` or ``"python"``, for logs and benchmark reports.
    REASON: Why the Python path is used ("" when the extension is in use).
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
