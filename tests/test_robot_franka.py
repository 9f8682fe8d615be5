"""The Franka backend (robot.franka*): against the installed pylibfranka, and its loop logic.

No robot can be reached from these machines, so two kinds of test:

- against the **real** pylibfranka classes: every call the backend makes binds to the
  signature the bindings declare (parsed from their pybind11 docstrings, argument counts and
  fixed sizes), the command type is the real ``Torques``, the exceptions the real ones, and
  connections go to 127.0.0.1 only, where nothing listens;
- the backend's **loop logic** (state conversion, the clock seam, the hold on a
  ``ControlException``, recovery on the operator's command, the gripper off the loop) with
  **stand-ins for the robot and its active control object** (``_Robot``, ``_Control``,
  ``_State``): they record each call and check it against the real signature first.
"""

from __future__ import annotations

import inspect
import re
import socket
import subprocess
import sys
import threading
from multiprocessing import Pipe
from pathlib import Path
from types import SimpleNamespace
from typing import Any

import numpy as np
import pytest

pylibfranka = pytest.importorskip(
    "pylibfranka", reason="pylibfranka (telemap[franka], wheels for CPython 3.11) not importable"
)

from own_thread import in_own_thread  # noqa: E402

from telemap.core.clock import WallClock, tick_source  # noqa: E402
from telemap.core.loop import run_loop  # noqa: E402
from telemap.errors import TelemapError  # noqa: E402
from telemap.robot.errors import RobotError  # noqa: E402
from telemap.robot.franka import FrankaBackend  # noqa: E402
from telemap.robot.franka_connect import (  # noqa: E402
    FrankaConfig,
    RobotConnectionError,
    connect,
    probe_fci,
)
from telemap.robot.franka_gripper import GripperClient, GripperParameters, serve  # noqa: E402
from telemap.robot.franka_model import (  # noqa: E402
    FrankaModel,
    check_models,
    without_gravity,
)
from telemap.robot.model import Q_HOME, PandaModel  # noqa: E402
from telemap.robot.types import Pose  # noqa: E402
from telemap.signals import StopFlag  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
LOOPBACK = "127.0.0.1"


# -- the real signatures -------------------------------------------------------------------
def _split_top(text: str) -> list[str]:
    """Split a parameter list at commas outside brackets and quotes."""
    parts, depth, quote, cur = [], 0, "", []
    for ch in text:
        if quote:
            quote = "" if ch == quote else quote
        elif ch in "'\"":
            quote = ch
        elif ch in "[(":
            depth += 1
        elif ch in "])":
            depth -= 1
        elif ch == "," and depth == 0:
            parts.append("".join(cur).strip())
            cur = []
            continue
        cur.append(ch)
    if "".join(cur).strip():
        parts.append("".join(cur).strip())
    return parts


def _signatures(cls: type, name: str) -> list[tuple[inspect.Signature, dict[str, int]]]:
    """The overloads pybind11 declares for ``cls.name``: signature, fixed sizes by param."""
    out = []
    for line in (getattr(cls, name).__doc__ or "").splitlines():
        m = re.match(rf"^(?:\d+\. )?{re.escape(name)}\((.*)\) -> .*$", line.strip())
        if not m or m.group(1) == "*args, **kwargs":
            continue
        params, sizes = [], {}
        for part in _split_top(m.group(1)):
            pname, _, rest = part.partition(":")
            pname = pname.strip()
            default = 0 if "=" in rest.rsplit("]", 1)[-1] else inspect.Parameter.empty
            params.append(inspect.Parameter(pname, inspect.Parameter.POSITIONAL_OR_KEYWORD,
                                            default=default))  # fmt: skip
            size = re.search(r"FixedSize\((\d+)\)", rest)
            if size:
                sizes[pname] = int(size.group(1))
        out.append((inspect.Signature(params), sizes))
    assert out, f"no signature of {cls.__name__}.{name} in its docstring"
    return out


def _check_call(cls: type, name: str, args: tuple, kwargs: dict) -> None:
    """The call binds to one of the real overloads, with the declared fixed sizes."""
    errors = []
    for sig, sizes in _signatures(cls, name):
        try:
            bound = sig.bind(None, *args, **kwargs)
        except TypeError as exc:
            errors.append(str(exc))
            continue
        bad = {
            p: len(v)
            for p, v in bound.arguments.items()
            if p in sizes and hasattr(v, "__len__") and len(v) != sizes[p]
        }
        if not bad:
            return
        errors.append(f"sizes {bad} != {sizes}")
    raise AssertionError(f"{cls.__name__}.{name}{args}{kwargs} fits no real overload: {errors}")


# -- stand-ins (recording, checked against the real signatures) -------------------------------
class _Duration:
    def __init__(self, s: float) -> None:
        self.s = s

    def to_sec(self) -> float:
        return self.s


class _State:
    """Stand-in for pylibfranka.RobotState (it has no Python constructor)."""

    def __init__(self, q: np.ndarray, dq: np.ndarray, t_s: float, O_T_EE: list | None = None):
        self.q, self.dq, self.time = list(q), list(dq), _Duration(t_s)
        self.O_T_EE = O_T_EE if O_T_EE is not None else list(np.eye(4).ravel(order="F"))
        self.last_motion_errors = "[joint_reflex]"


class _Control:
    """Stand-in for pylibfranka.ActiveControlBase: readOnce gives the next 1 kHz state."""

    def __init__(self, robot: _Robot) -> None:
        self.robot = robot
        self.commands: list[list[float]] = []
        self.fail_on_write: BaseException | None = None

    def readOnce(self) -> tuple[_State, _Duration]:
        _check_call(pylibfranka.ActiveControlBase, "readOnce", (), {})
        return self.robot.next_state(), _Duration(self.robot.gap_s)

    def writeOnce(self, cmd: Any) -> None:
        assert isinstance(cmd, pylibfranka.Torques)  # the real command type
        if self.fail_on_write is not None:
            raise self.fail_on_write
        self.commands.append(list(cmd.tau_J))


class _Robot:
    """Stand-in for pylibfranka.Robot: a state stream 1 ms apart, recorded calls."""

    def __init__(self) -> None:
        self.t_s = 0.0
        self.gap_s = 0.001
        self.calls: list[str] = []
        self.controls: list[_Control] = []

    def next_state(self) -> _State:
        self.t_s += self.gap_s
        q = np.array(Q_HOME) + self.t_s
        return _State(q, np.full(7, 0.5), self.t_s)

    def read_once(self) -> _State:
        _check_call(pylibfranka.Robot, "read_once", (), {})
        self.calls.append("read_once")
        return self.next_state()

    def start_torque_control(self) -> _Control:
        _check_call(pylibfranka.Robot, "start_torque_control", (), {})
        self.calls.append("start_torque_control")
        self.controls.append(_Control(self))
        return self.controls[-1]

    def automatic_error_recovery(self) -> None:
        _check_call(pylibfranka.Robot, "automatic_error_recovery", (), {})
        self.calls.append("automatic_error_recovery")


def _backend(robot: _Robot | None = None) -> FrankaBackend:
    errors = (pylibfranka.ControlException, pylibfranka.CommandException)
    return FrankaBackend(robot or _Robot(), None, errors=errors, torques=pylibfranka.Torques)


# -- the real classes -----------------------------------------------------------------------
def test_every_class_and_call_the_backend_uses_exists_in_pylibfranka() -> None:
    for cls, names in {
        pylibfranka.Robot: ("read_once", "start_torque_control", "automatic_error_recovery",
                            "set_collision_behavior", "set_load", "load_model"),
        pylibfranka.ActiveControlBase: ("readOnce", "writeOnce"),
        pylibfranka.Model: ("mass", "gravity", "coriolis", "zero_jacobian"),
        pylibfranka.Gripper: ("grasp", "move", "read_once"),
    }.items():  # fmt: skip
        for name in names:
            assert _signatures(cls, name)
    assert pylibfranka.RealtimeConfig.kEnforce is not pylibfranka.RealtimeConfig.kIgnore
    assert issubclass(pylibfranka.ControlException, RuntimeError)
    assert len(pylibfranka.Torques([0.0] * 7).tau_J) == 7


def test_the_collision_behaviour_and_load_calls_fit_the_real_signatures() -> None:
    """connect()'s calls to the Robot, replayed on a recorder, bind to the real overloads."""
    cfg = FrankaConfig(host=LOOPBACK, load_mass_kg=0.5)
    lower = [0.8 * t for t in cfg.torque_thresholds_nm]
    flower = [0.8 * f for f in cfg.force_thresholds]
    upper, fupper = list(cfg.torque_thresholds_nm), list(cfg.force_thresholds)
    _check_call(pylibfranka.Robot, "set_collision_behavior", (lower, upper, flower, fupper), {})
    _check_call(pylibfranka.Robot, "set_load", (0.5, list(cfg.load_com_m), [0.0] * 9), {})
    _check_call(pylibfranka.Robot, "__init__", (LOOPBACK, pylibfranka.RealtimeConfig.kEnforce), {})
    p = GripperParameters()
    _check_call(pylibfranka.Gripper, "grasp", (0.0, p.speed_mps, p.force_n),
                {"epsilon_inner": 0.005, "epsilon_outer": p.epsilon_outer_m})  # fmt: skip
    _check_call(pylibfranka.Gripper, "move", (p.open_width_m, p.speed_mps), {})
    with pytest.raises(AssertionError, match="fits no real overload"):
        _check_call(pylibfranka.Robot, "set_collision_behavior", ([1.0] * 6,) * 4, {})


def _loopback_port_free(port: int) -> bool:
    with socket.socket() as s:
        return s.connect_ex((LOOPBACK, port)) != 0


def test_connect_to_loopback_where_nothing_listens_is_one_clear_error() -> None:
    if not _loopback_port_free(1337):
        pytest.skip("something listens on 127.0.0.1:1337")
    with pytest.raises(RobotConnectionError, match=r"127\.0\.0\.1:1337 \(connection refused\)"):
        connect(FrankaConfig(host=LOOPBACK))
    with pytest.raises(RobotConnectionError):
        probe_fci(LOOPBACK, 0.5)


_HANG_UP = """
import socket
s = socket.socket()
s.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
s.bind(("127.0.0.1", 1337))
s.listen(4)
print("ready", flush=True)
for _ in range(2):  # the probe, then libfranka
    conn, _ = s.accept()
    conn.close()
"""


def test_libfranka_s_own_refusal_is_one_line_too() -> None:
    """The probe passes (a loopback listener that hangs up at once), then the real Robot()
    fails. The listener is a process: pylibfranka keeps the GIL while it connects."""
    if not _loopback_port_free(1337):
        pytest.skip("something listens on 127.0.0.1:1337")
    srv = subprocess.Popen([sys.executable, "-c", _HANG_UP], stdout=subprocess.PIPE, text=True)
    try:
        assert srv.stdout is not None
        assert srv.stdout.readline().strip() == "ready"
        with pytest.raises(
            RobotConnectionError, match=r"^--robot-host 127\.0\.0\.1: libfranka: TCP"
        ):  # in a thread of its own: Robot() puts its calling thread under SCHED_FIFO
            in_own_thread(
                lambda: connect(FrankaConfig(host=LOOPBACK, realtime_enforce=False, gripper=False))
            )
    finally:
        srv.kill()
        srv.wait(10)


def test_the_gripper_process_reports_an_unreachable_gripper_in_one_line() -> None:
    if not _loopback_port_free(1338):
        pytest.skip("something listens on 127.0.0.1:1338")
    with pytest.raises(RobotError, match=r"^gripper at 127\.0\.0\.1: NetworkException"):
        GripperClient(LOOPBACK, connect_timeout_s=20.0)


def test_the_cli_refuses_an_unreachable_robot_with_exit_2_and_no_run_dir(tmp_path: Path) -> None:
    if not _loopback_port_free(1337):
        pytest.skip("something listens on 127.0.0.1:1337")
    run_dir = tmp_path / "run"
    cmd = [sys.executable, "-m", "telemap", "local", "--robot", "franka",
           "--robot-host", LOOPBACK, "--run-dir", str(run_dir)]  # fmt: skip
    proc = subprocess.run(cmd, capture_output=True, text=True, timeout=60, cwd=tmp_path)
    assert proc.returncode == 2, proc.stderr
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1, proc.stderr
    assert "--robot-host 127.0.0.1" in lines[0]
    assert not run_dir.exists()


@pytest.mark.parametrize(
    ("argv", "needle"),
    [
        (["remote", "--robot", "franka"], "--robot-host HOST"),
        (["remote", "--robot-host", LOOPBACK], "--robot-host '127.0.0.1': needs --robot franka"),
        (["local", "--robot", "franka", "--robot-host", "999.1.1.1"],
         "--robot-host '999.1.1.1': not an IPv4 address"),
        (["local", "--robot", "franka", "--robot-host", LOOPBACK, "--operator", "virtual"],
         "--operator virtual"),
        (["remote", "--robot", "franka", "--robot-host", LOOPBACK, "--rate", "500"], "--rate"),
        (["remote", "--robot-model", "franka"], "--robot-model franka needs --robot franka"),
    ],
)  # fmt: skip
def test_bad_robot_options_exit_2_naming_the_option(argv: list[str], needle: str) -> None:
    proc = subprocess.run([sys.executable, "-m", "telemap", *argv], capture_output=True,
                          text=True, timeout=60)  # fmt: skip
    assert proc.returncode == 2
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1, proc.stderr
    assert needle in lines[0]


# -- the loop logic, with stand-ins --------------------------------------------------------------
def test_read_converts_the_robot_state_and_the_clock_brings_the_next() -> None:
    robot = _Robot()
    b = _backend(robot)
    js = b.read()
    np.testing.assert_allclose(js.q, np.array(Q_HOME) + 0.001)
    np.testing.assert_allclose(js.dq, 0.5)
    assert js.time_s == pytest.approx(0.001)
    assert "start_torque_control" not in robot.calls  # not before the first command
    timing = b.clock.wait()
    assert b.read().time_s == pytest.approx(0.002)
    assert timing.period_ns == 1_000_000
    assert timing.overruns == 0


def test_the_loop_takes_its_tick_from_a_backend_clock_and_the_wall_clock_otherwise() -> None:
    b = _backend()
    assert tick_source(b, 1000.0) is b.clock
    assert isinstance(tick_source(SimpleNamespace(clock=None), 1000.0), WallClock)
    assert isinstance(tick_source(SimpleNamespace(), 1000.0), WallClock)


def test_the_first_write_starts_torque_control_and_commands_follow_each_read() -> None:
    robot = _Robot()
    b = _backend(robot)
    for k in range(3):
        b.write(np.full(7, float(k)))
        b.clock.wait()
    assert robot.calls.count("start_torque_control") == 1
    assert robot.controls[0].commands == [[0.0] * 7, [1.0] * 7, [2.0] * 7]
    with pytest.raises(RobotError, match="7 finite numbers"):
        b.write(np.array([np.nan] * 7))


def test_a_missed_packet_is_an_overrun_of_the_robot_clock() -> None:
    robot = _Robot()
    b = _backend(robot)
    b.write(np.zeros(7))
    robot.gap_s = 0.003
    timing = b.clock.wait()
    assert timing.period_ns == 3_000_000
    assert timing.overruns == 1
    assert timing.slack_ns < 0


def test_a_control_exception_holds_and_recovery_waits_for_the_operator() -> None:
    robot = _Robot()
    b = _backend(robot)
    b.write(np.zeros(7))
    robot.controls[0].fail_on_write = pylibfranka.ControlException("libfranka: joint_reflex")
    b.write(np.ones(7))
    assert b.fault is not None
    assert "joint_reflex" in b.fault
    assert "kill -USR1" in b.fault
    sent = len(robot.controls[0].commands)
    for _ in range(5):  # holding: nothing sent, the clock goes on with plain reads
        b.write(np.ones(7))
        b.clock.wait()
    assert len(robot.controls[0].commands) == sent
    assert "automatic_error_recovery" not in robot.calls  # never automatic
    b.request_recovery()
    b.clock.wait()
    assert robot.calls.count("automatic_error_recovery") == 1
    assert b.fault is None
    assert b.recoveries == 1
    b.write(np.full(7, 2.0))  # a new torque control starts
    assert len(robot.controls) == 2
    assert robot.controls[1].commands == [[2.0] * 7]


def test_run_loop_reports_the_hold_and_resets_the_controller_after_recovery() -> None:
    """run_loop around a stand-in site core whose tick reads and writes the backend."""
    robot = _Robot()
    b = _backend(robot)
    events: list[str] = []
    resets: list[int] = []
    core = SimpleNamespace(
        opts=SimpleNamespace(
                rate_hz=1000.0, duration_s=0.02, realtime=False, cpu=None, site="local",
                clock="realtime",
            ),
        robot=b, ticks=0, slack_ms=0.0, events=events, phase_means_ms=dict,
        ctl=SimpleNamespace(reset=lambda: resets.append(core.ticks)),
        event=lambda text, level="INFO": events.append(f"{level} {text}"),
    )  # fmt: skip

    def tick(now_ns: int) -> None:
        b.read()
        if core.ticks == 5:
            robot.controls[0].fail_on_write = pylibfranka.ControlException("cartesian_reflex")
        if core.ticks == 10:
            b.request_recovery()
        b.write(np.zeros(7))
        core.ticks += 1

    core.tick = tick
    timing = in_own_thread(lambda: run_loop(core, StopFlag()))  # type: ignore[arg-type]
    assert core.ticks == 20
    assert timing["period_ms"]["p50"] == pytest.approx(1.0)  # the robot's Duration
    assert any(e.startswith("WARN robot fault, holding: ControlException") for e in events)
    assert any("robot recovered" in e for e in events)
    assert len(resets) == 1


def test_the_gripper_worker_runs_off_the_loop_and_keeps_the_newest_command() -> None:
    """serve() in a thread with a stand-in Gripper whose grasp blocks until released."""
    release = threading.Event()
    calls: list[tuple[str, tuple, dict]] = []

    class _Gripper:
        def grasp(self, *args: Any, **kwargs: Any) -> bool:
            _check_call(pylibfranka.Gripper, "grasp", args, kwargs)
            calls.append(("grasp", args, kwargs))
            release.wait(10)
            return True

        def move(self, *args: Any) -> bool:
            _check_call(pylibfranka.Gripper, "move", args, {})
            calls.append(("move", args, {}))
            return True

        def read_once(self) -> Any:
            return SimpleNamespace(width=0.08 if calls[-1][0] == "move" else 0.02)

    loop_end, worker_end = Pipe()
    t = threading.Thread(target=serve, args=(_Gripper(), worker_end, GripperParameters()))
    t.start()
    loop_end.send(True)  # returns at once: the grasp blocks in the worker
    while not calls:
        release.wait(0.001)
    loop_end.send(False)
    loop_end.send(True)
    loop_end.send(False)  # the newest of the three queued commands wins
    release.set()
    reports = [loop_end.recv(), loop_end.recv()]
    loop_end.send(None)
    t.join(10)
    assert [c[0] for c in calls] == ["grasp", "move"]
    assert reports == [("done", True, True, 0.02, ""), ("done", False, True, 0.08, "")]


# -- the model --------------------------------------------------------------------------------
class _PinocchioAsFranka:
    """Stand-in for pylibfranka.Model: Pinocchio at the base frame O, libfranka's layout
    (flat, column-major), so the frame handling and the check can be tested."""

    def __init__(self, tcp_offset_m: float = 0.0, extra_kg_m: float = 0.0) -> None:
        self.pm = PandaModel(armature_kgm2=0.0)
        self.tcp_offset_m, self.extra_kg_m = tcp_offset_m, extra_kg_m

    def state(self, q: np.ndarray, dq: np.ndarray) -> _State:
        p, R = self.pm.forward_kinematics(q)
        T = np.eye(4)
        T[:3, :3], T[:3, 3] = R, p + R @ [0, 0, self.tcp_offset_m]
        return _State(q, dq, 0.0, list(T.ravel(order="F")))

    def mass(self, s: _State) -> list:
        return list(self.pm.mass_matrix(np.array(s.q)).ravel(order="F"))

    def gravity(self, s: _State) -> list:
        g = self.pm.gravity(np.array(s.q))
        g[1] += self.extra_kg_m * 9.81  # a load the URDF does not know
        return list(g)

    def coriolis(self, s: _State) -> list:
        gless = without_gravity(PandaModel(armature_kgm2=0.0))
        return list(gless.compute(np.array(s.q), np.array(s.dq)).nle)

    def zero_jacobian(self, s: _State) -> list:
        J = self.pm.jacobian(np.array(s.q))
        return list(J.ravel(order="F"))


def test_without_gravity_leaves_only_the_coriolis_term() -> None:
    q, dq = np.array(Q_HOME), np.linspace(-0.5, 0.5, 7)
    full, gless = PandaModel(), without_gravity(PandaModel())
    assert np.allclose(gless.compute(q, np.zeros(7)).nle, 0.0)
    c = gless.compute(q, dq).nle.copy()
    np.testing.assert_allclose(c, full.compute(q, dq).nle - full.gravity(q), atol=1e-9)


def test_the_robot_model_in_the_workspace_frame_matches_pinocchio_there() -> None:
    base = Pose.from_xyz_yaw([0.3, -0.2, 0.75], 0.4)
    fake = _PinocchioAsFranka()
    q, dq = np.array(Q_HOME) + 0.1, np.linspace(-0.3, 0.3, 7)
    backend = SimpleNamespace(last_state=fake.state(q, dq), model=fake)
    t = FrankaModel(backend, base).compute(q, dq, mass_matrix=True)
    ref = without_gravity(PandaModel(base=base, armature_kgm2=0.0)).compute(q, dq)
    np.testing.assert_allclose(t.H, ref.H, atol=1e-9)
    np.testing.assert_allclose(t.J, ref.J, atol=1e-9)
    np.testing.assert_allclose(t.nle, ref.nle, atol=1e-9)
    np.testing.assert_allclose(t.twist, ref.J @ dq, atol=1e-9)


def test_the_start_check_passes_the_same_model_and_refuses_a_wrong_tcp_or_load() -> None:
    q = np.array(Q_HOME)
    ok = _PinocchioAsFranka()
    check = check_models(PandaModel(armature_kgm2=0.0), ok, ok.state(q, np.zeros(7)))
    assert check.gravity_nm < 1e-9
    assert check.jacobian < 1e-9
    assert check.position_m < 1e-9
    wrong_tcp = _PinocchioAsFranka(tcp_offset_m=0.05)
    with pytest.raises(RobotError, match=r"position_m=0\.05 > 0\.005.*F_T_EE"):
        check_models(PandaModel(armature_kgm2=0.0), wrong_tcp, wrong_tcp.state(q, np.zeros(7)))
    load = _PinocchioAsFranka(extra_kg_m=0.5)
    with pytest.raises(TelemapError, match=r"gravity_nm=4\.9"):
        check_models(PandaModel(armature_kgm2=0.0), load, load.state(q, np.zeros(7)))
