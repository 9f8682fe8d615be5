"""Which implementation of the per-message kernels runs: the C extension or pure Python.

:mod:`telemap.protocol._native` (``protocol/_native.c``) is the validation of
:class:`~protocol.messages.EEState` (its ``__post_init__``) and the recording of its
statistics (:meth:`~protocol.stats.DirectionStats.record_state`) in C. It is built by
``pip install`` when a C compiler is present and is optional: without it both fall back
to their pure-Python reference, which accepts and refuses the same values with the same
reasons and records the same figures (tested in ``tests/test_protocol_native.py``), at a
few microseconds more per message. ``TELEMAP_NATIVE=0`` forces the Python path, for
:mod:`telemap.robot.native` too.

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
        from telemap.protocol import _native
    except ImportError as exc:  # not built: no compiler at install time, or a source tree
        return None, f"telemap.protocol._native is not built ({exc})"
    return _native, ""


ext, REASON = _load()
BACKEND = "c" if ext is not None else "python"
