"""Importing ``telemap.mapping`` loads numpy only: no zenoh, mujoco, pinocchio, rerun, ..."""

from __future__ import annotations

import json
import subprocess
import sys

HEAVY = ("zenoh", "mujoco", "pinocchio", "rerun", "matplotlib", "msgpack", "pyarrow")


def test_importing_mapping_loads_no_heavy_dependency() -> None:
    # a fresh interpreter, so that modules imported by other tests cannot mask a leak
    code = (
        "import json, sys\n"
        "import telemap.mapping, telemap.mapping.examples\n"
        "from telemap.mapping import LocallyLinearMapping, DiffeomorphicMapping, DirectMapping\n"
        "print(json.dumps(sorted(sys.modules)))\n"
    )
    out = subprocess.run(
        [sys.executable, "-c", code], check=True, capture_output=True, text=True, timeout=60
    ).stdout
    loaded = json.loads(out)
    assert "numpy" in loaded  # the probe really ran the import
    leaked = [m for m in loaded if m.split(".")[0] in HEAVY]
    assert leaked == []


def test_public_names() -> None:
    from telemap import mapping

    assert set(mapping.__all__) == {
        "Chart",
        "DiffeomorphicMapping",
        "DirectMapping",
        "LocallyLinearMapping",
        "Mapping",
        "MappingError",
    }
    from telemap.errors import TelemapError

    assert issubclass(mapping.MappingError, TelemapError)
    assert issubclass(mapping.MappingError, ValueError)
    for name in ("LocallyLinearMapping", "DiffeomorphicMapping", "DirectMapping"):
        assert issubclass(getattr(mapping, name), mapping.Mapping)
