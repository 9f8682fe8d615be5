"""Scene files: every shipped scenario loads, is plausible, and bad files are explained."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from telemap.mapping import LocallyLinearMapping
from telemap.robot.errors import SceneError
from telemap.robot.model import PandaModel
from telemap.robot.scene import SCENARIOS, load_scenario


@pytest.mark.parametrize("name", SCENARIOS)
def test_shipped_scenarios_load_and_give_a_valid_locally_linear_mapping(name: str) -> None:
    s = load_scenario(name)
    assert s.name == name
    assert s.local.object_ids == s.remote.object_ids
    X, Y = s.local.positions_m, s.remote.positions_m
    assert X.shape == Y.shape
    assert X.shape[0] >= 4
    assert np.abs(X - Y).max() > 0.02  # different placements on the two sides
    m = LocallyLinearMapping(X, Y)  # raises if the cyclic orders differ
    for i in range(len(X)):
        y, _ = m.forward(X[i], None, center=i)
        np.testing.assert_allclose(y, Y[i], atol=1e-9)


@pytest.mark.parametrize("name", SCENARIOS)
def test_every_grasp_point_is_reachable_from_above(name: str) -> None:
    s = load_scenario(name)
    for ws in (s.local, s.remote):
        model = PandaModel(ws.base)
        _, R_down = model.forward_kinematics(ws.q0)
        for obj in ws.objects:
            for dz in (0.0, 0.1):
                q = model.inverse_kinematics(obj.position_m + np.array([0, 0, dz]), R_down)
                assert np.isfinite(q).all()


def test_names_aliases_and_paths() -> None:
    assert load_scenario("valves").name == "valves-c1"
    path = load_scenario("pick-and-place").source
    assert load_scenario(path).name == "pick-and-place"
    with pytest.raises(SceneError, match=r"unknown scenario 'nope'.*pick-and-place"):
        load_scenario("nope")
    with pytest.raises(SceneError, match="does not exist"):
        load_scenario("/no/such/file.toml")


def test_the_moving_scene_moves_only_remote_balls() -> None:
    s = load_scenario("moving-balls")
    assert s.local.motion is None
    assert s.remote.motion is not None
    assert set(s.remote.motion.objects) == set(s.task.balls)


def _write(tmp_path: Path, text: str) -> Path:
    p = tmp_path / "bad.toml"
    p.write_text(text)
    return p


BASE = load_scenario("valves-c1").source.read_text()


@pytest.mark.parametrize(
    ("old", "new", "match"),
    [
        ('kind = "valves"', 'kind = "juggling"', r"kind: 'juggling' is not one of"),
        (
            "position_m = [0.45, -0.25, 0.12]",
            'position_m = [0.45, "x", 0.12]',
            r"local\.objects\[0\]\.position_m: expected 3 finite numbers, "
            r"got \[0\.45, 'x', 0\.12\]",
        ),
        (
            "position_m = [0.45, -0.25, 0.12]",
            "position_m = [0.45, -0.25, -0.12]",
            r"local\.objects\[0\]\.position_m: 'valve_1' at z = -0\.12 m is below the table",
        ),
        (
            "position_m = [0.45, -0.25, 0.12]",
            "position_m = [2.45, -0.25, 0.12]",
            r"outside the workspace box",
        ),
        (
            'id = "valve_4"\nkind = "valve"\ncolor = "orange"',
            'id = "valve_4"\nkind = "valve"\ncolor = "mauve"',
            "unknown colour 'mauve'",
        ),
        ("angle_deg = 90.0", "angle_deg = 500.0", r"task\.angle_deg: 500\.0 is outside"),
        ("angle_deg = 90.0", "angle_deg = 90.0\nspeed = 3", r"task\.speed: unknown key"),
        (
            'valves = ["valve_1",',
            'valves = ["valve_9",',
            r"task\.valves: 'valve_9' is not an object",
        ),
        ("yaw_deg = 0.0 }", "yaw_deg = true }", r"local\.base\.yaw_deg: expected a number"),
        ("[task]", "[task\n", "not valid TOML"),
    ],
)
def test_bad_scene_files_name_file_key_and_value(
    tmp_path: Path, old: str, new: str, match: str
) -> None:
    assert old in BASE
    path = _write(tmp_path, BASE.replace(old, new, 1))
    with pytest.raises(SceneError, match=match) as info:
        load_scenario(path)
    assert str(path) in str(info.value)


def test_objects_must_match_between_sides(tmp_path: Path) -> None:
    text = BASE.rsplit("[[remote.objects]]", 1)[0]  # drop the last remote valve
    with pytest.raises(SceneError, match="same object ids"):
        load_scenario(_write(tmp_path, text))
