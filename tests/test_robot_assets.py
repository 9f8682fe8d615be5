"""The Panda description is found in the installed example-robot-data wheel."""

from __future__ import annotations

from telemap.robot.assets import panda_package_root, panda_urdf_path


def test_urdf_is_found_and_its_meshes_resolve() -> None:
    urdf = panda_urdf_path()
    assert urdf.is_file()
    assert urdf.name == "panda.urdf"
    text = urdf.read_text()
    assert "package://example-robot-data/robots/panda_description/meshes/collision/" in text
    root = panda_package_root()
    mesh = root / "example-robot-data/robots/panda_description/meshes/collision/link0.stl"
    assert mesh.is_file()
