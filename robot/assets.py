"""Locate the Franka Panda description shipped by the ``example-robot-data`` wheel.

The wheel has no Python module: it installs files under
``<site-packages>/cmeel.prefix/share/example-robot-data/robots/panda_description``. The
files are found through the installed distribution's metadata (never downloaded, never a
hard-coded path), with ``sys.prefix``/``sysconfig`` as a fallback.
"""

from __future__ import annotations

import functools
import importlib.metadata
import sys
import sysconfig
from pathlib import Path

from telemap.robot.errors import RobotError

__all__ = ["panda_package_root", "panda_urdf_path"]

_URDF_SUFFIX = "example-robot-data/robots/panda_description/urdf/panda.urdf"


@functools.cache
def panda_urdf_path() -> Path:
    """Path of ``panda.urdf`` in the installed ``example-robot-data`` wheel.

    Raises:
        RobotError: The wheel is not installed or does not contain the Panda.
    """
    candidates: list[Path] = []
    try:
        dist = importlib.metadata.distribution("example-robot-data")
    except importlib.metadata.PackageNotFoundError:
        dist = None
    if dist is not None and dist.files is not None:
        for f in dist.files:
            if str(f).replace("\\", "/").endswith(_URDF_SUFFIX):
                candidates.append(Path(str(dist.locate_file(f))))
    for base in {sysconfig.get_paths()["purelib"], sysconfig.get_paths()["platlib"], sys.prefix}:
        candidates.append(Path(base) / "cmeel.prefix" / "share" / _URDF_SUFFIX)
        candidates.append(Path(base) / "share" / _URDF_SUFFIX)
    for path in candidates:
        if path.is_file():
            return path.resolve()
    raise RobotError(
        "cannot find the Panda URDF of the example-robot-data wheel (looked for "
        f"{_URDF_SUFFIX!r} in the installed distribution and under {sys.prefix!r}); "
        "install it with: pip install example-robot-data"
    )


def panda_package_root() -> Path:
    """Directory that ``package://`` URIs of the Panda URDF are relative to."""
    # .../share/example-robot-data/robots/panda_description/urdf/panda.urdf -> .../share
    return panda_urdf_path().parents[4]
