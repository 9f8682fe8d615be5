"""The robots and the objects in the recording: joints per sample, meshes static, bad URDFs."""

from pathlib import Path

import numpy as np
import pytest

from telemap import ConfigError
from telemap.core.recording import (
    Recorder,
    RecordingConfig,
    SceneSpec,
    read_entities,
    read_series,
    read_static,
)
from telemap.core.recording.scene import ARM_JOINTS, FINGER_JOINTS
from telemap.robot.scene import load_scenario
from telemap.robot.world import SimulatedWorkspace


def _record(path: Path, scenario: str, site: str, n: int) -> tuple[SimulatedWorkspace, list]:
    ws = load_scenario(scenario).workspace(site)
    sim = SimulatedWorkspace(ws, seed=3)
    cfg = RecordingConfig(run_id="scene", path=path, flush_period_s=0.05, capacity=64)
    qs = []
    with Recorder(cfg, site, ("age_ms",), scene=SceneSpec.of(ws), backend=sim) as rec:
        for i in range(n):
            for _ in range(10):  # 10 ms of the moving boards between samples
                sim.step()
            js = sim.read()
            q = js.q + 0.01 * i  # the arm "moves": each sample has other angles
            qs.append(q)
            quat = np.array([1.0, 0, 0, 0])
            rec.sample(js.time_s, [0.0], np.zeros((2, 3)), quat, q, 0.02 + 1e-4 * i)
    assert rec.errors == 0
    return sim, qs


def test_one_transform_per_joint_per_sample_and_the_meshes_static(tmp_path: Path) -> None:
    path = tmp_path / "remote.rrd"
    n = 150
    sim, qs = _record(path, "moving-balls", "remote", n)
    rows = read_entities(path)
    for joint in (*ARM_JOINTS, *FINGER_JOINTS):
        assert rows.get(f"remote/tf/{joint}") == n, f"{joint}: {rows.get(f'remote/tf/{joint}')}"
    # joint 1 turns about z: its transform's quaternion is (0, 0, sin q/2, cos q/2) (xyzw)
    _t, quat = read_series(path, "remote/tf/panda_joint1", "Transform3D:quaternion")
    q1 = np.array([q[0] for q in qs])
    np.testing.assert_allclose(np.abs(quat[:, 2]), np.abs(np.sin(q1 / 2)), atol=1e-6)
    # each finger moves by half the gripper opening
    _t, tr = read_series(path, "remote/tf/panda_finger_joint1", "Transform3D:translation")
    assert np.ptp(tr[:, 1]) == pytest.approx(0.5 * 1e-4 * (n - 1), rel=1e-3)  # along y
    static = read_static(path)
    meshes = [e for e, c in static.items() if "visual_geometries" in e and "Asset3D:blob" in c]
    links = {e.split("/")[3] for e in meshes}
    assert {f"panda_link{k}" for k in range(8)} | {"panda_hand"} <= links
    assert "Transform3D:parent_frame" in static["remote/robot_base"]
    # the moving boards moved, and the ball is drawn where the simulator has it
    _t, ball = read_series(path, "remote/world/scene/ball_red", "Transform3D:translation")
    assert len(ball) == n
    assert np.linalg.norm(ball[-1] - ball[0]) > 1e-4
    np.testing.assert_allclose(ball[-1], sim.grasp_point_m("ball_red"), atol=1e-3)
    assert rows.get("remote/world/scene/ball_red_board", 0) >= n
    for shape in ("Ellipsoids3D:half_sizes", "Cylinders3D:radii"):
        assert any(shape in c for c in static.values()), shape


def test_each_valve_handle_has_a_pose_per_sample_and_its_stand_is_static(tmp_path: Path) -> None:
    path = tmp_path / "local.rrd"
    _record(path, "valves-c1", "local", 20)
    for k in range(1, 5):
        t, _ = read_series(path, f"local/world/scene/valve_{k}", "Transform3D:quaternion")
        assert len(t) == 20
        assert f"local/world/scene/valve_{k}_stand" in read_static(path)
    assert "local/world/scene/table" in read_static(path)


def test_a_urdf_that_cannot_be_found_is_an_error_at_start(tmp_path: Path) -> None:
    ws = load_scenario("pick-and-place").local
    with pytest.raises(ConfigError, match="no robot URDF at"):
        SceneSpec.of(ws, urdf_path=tmp_path / "missing.urdf")


def test_a_urdf_rerun_cannot_load_stops_the_recorder_at_start(tmp_path: Path) -> None:
    bad = tmp_path / "bad.urdf"
    bad.write_text("<robot name='x'><link name=")
    ws = load_scenario("pick-and-place").local
    cfg = RecordingConfig(run_id="bad", path=tmp_path / "local.rrd")
    with pytest.raises(ConfigError, match="cannot load the robot URDF"):
        Recorder(cfg, "local", (), scene=SceneSpec.of(ws, urdf_path=bad))


def test_a_urdf_without_the_panda_joints_is_refused(tmp_path: Path) -> None:
    urdf = tmp_path / "one.urdf"
    urdf.write_text("<robot name='one'><link name='base'/></robot>")
    ws = load_scenario("pick-and-place").local
    cfg = RecordingConfig(run_id="one", path=tmp_path / "local.rrd")
    with pytest.raises(ConfigError, match="has no joint panda_joint1"):
        Recorder(cfg, "local", (), scene=SceneSpec.of(ws, urdf_path=urdf))
