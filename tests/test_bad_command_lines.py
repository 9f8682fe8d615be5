"""Every option of every subcommand: a bad value is refused with exit 2 and one line.

The walk iterates the real parser's actions, so an option added without a bad value here
fails :func:`test_every_option_has_a_bad_value`. Each bad value goes through
``telemap.cli.main`` in this process, with whatever would start something (a site's loop,
the demo's processes, a router, a viewer) replaced by a trap: a bad value must be refused
before any of it, and the demo must leave nothing behind. The few that once ended in a
traceback also run as real processes.
"""

from __future__ import annotations

import argparse
import importlib.util
import os
import re
import subprocess
import sys
from pathlib import Path
from typing import Any

import pytest

from telemap.cli import COMMANDS, build_parser, main

# option -> a bad value (a string), for every command that has that option. "{file}" is a
# regular file, "{dir}" a directory.
BAD: dict[str, str] = {
    # the sites (and, where the demo has the same option, the demo)
    "--scenario": "/no/such/scene.toml",
    "--mapping": "curved",
    "--threshold": "wide",
    "--neighbors": "2",
    "--seed": "-1",
    "--cpu": "99",
    "--operator": "robot",
    "--duration": "1e9",
    "--rate": "5",
    "--watchdog": "1us",
    "--run-dir": "{file}",
    "--run-id": "",
    "--record": "{file}/x.rrd",
    "--connect-viewer": "carrier-pigeon",
    "--sample-every": "0",
    "--stop-after-task": "soon",
    "--stop-after-plan": "soon",
    "--mode": "server",
    "--connect": "tcp/999.1.1.1:99999",
    "--listen": "tcp/127.0.0.1:99999",
    "--config": "/no/such/zenoh.json5",
    "--session": "a/b",
    "--lease": "10ms",
    "--connect-timeout": "forever",
    "--clock": "sundial",  # the sites' and the experiment's
    "--passivity": "springs",  # the sites' and the demo's
    "--lockstep-timeout": "forever",
    "--latency": "-5ms",
    "--jitter": "fast",
    "--jitter-dist": "gaussian",
    "--loss": "150%",
    "--outage": "300ms",
    "--injection-seed": "x",
    "--robot": "kuka",
    "--robot-host": "999.1.1.1",
    "--robot-model": "cad",
    "--secure": "{file}",
    "--secure-session": "a/b",
    # certs
    "directory": "{file}",
    "--host": "not a host!",
    # the demo's own
    "--latency-l2r": "fast",
    "--latency-r2l": "-1ms",
    "--jitter-l2r": "fast",
    "--jitter-r2l": "fast",
    "--loss-l2r": "2",
    "--loss-r2l": "lots",
    "--name": "../escape",
    "--runs-dir": "{file}",
    # view
    "run": "/no/such/run",
    "--web-port": "0",
    "--grpc-port": "70000",
    "--bind": "everywhere",
    # plot-mapping
    "--out": "{dir}",
    "--rrd": "{file}/x.rrd",
    "--grid": "-1",
    "--margin": "nan",
    "--points": '{"local": [[0, 0, 0], [1, 0, 0], [2, 0, 0], [3, 0, 0]], "remote": "x"}',
    "--objects": "2",
    # experiment
    "sweep": "/no/such/sweep.toml",
    "--trials": "0",
    "--layer": "stiff",
    "--workers": "0",
    "--ray": "carrier-pigeon",
}
# per command, where the bad value differs
BAD_FOR: dict[tuple[str, str], str] = {
    ("demo", "--scenario"): "juggling",
    ("demo", "--record"): "{file}",
    ("demo", "--connect"): "carrier-pigeon",
    ("demo", "--watchdog"): "0",
    ("demo", "--outage"): "5s/1s",
    ("router", "--connect"): "tcp/127.0.0.1:99999",
    ("router", "--listen"): "tcp/999.1.1.1:7447",
    ("router", "--lease"): "soon",
    ("plot-mapping", "--seed"): "many",
    ("experiment", "--out"): "{file}",
}
# Refused, but not yet in one line naming the option and the value (other owners' options,
# reported to them): xfail, so that the walk still covers them and notices when they pass.
KNOWN_GAPS: dict[tuple[str, str], str] = {}
# options that take no value (flags) or only show help
FLAGS = {"-h", "--help"}
# words of the message for an option, where the option's name cannot be in it
NAMED_AS = {"run": "/no/such/run", "directory": "a-file"}


def _value_options(command: str) -> list[tuple[str, argparse.Action]]:
    parser = build_parser([command])
    sub = next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction))
    out = []
    for action in sub.choices[command]._actions:
        if action.nargs == 0 or set(action.option_strings) & FLAGS:
            continue
        long = [o for o in action.option_strings if o.startswith("--")]
        out.append((long[0] if long else action.dest, action))
    return out


CASES = [(c, o) for c in COMMANDS for o, _ in _value_options(c)]


def test_every_option_has_a_bad_value() -> None:
    missing = [(c, o) for c, o in CASES if (c, o) not in BAD_FOR and o not in BAD]
    assert not missing, f"add a bad value for {missing} to BAD"
    assert len(CASES) > 60
    assert {"experiment", "certs", "router"} <= {c for c, _ in CASES}


class StartedError(AssertionError):
    """Something was started although a value was bad."""


@pytest.fixture
def traps(monkeypatch: pytest.MonkeyPatch, tmp_path: Path) -> Path:
    """Nothing may start; work in an empty directory (the demo's default runs/ lands here)."""
    import telemap.cli.demo
    import telemap.cli.experiment.executors
    import telemap.cli.router
    import telemap.cli.runner
    import telemap.cli.view

    def trap(*args: Any, **kwargs: Any) -> Any:
        raise StartedError(f"started with {args!r}")

    monkeypatch.setattr(telemap.cli.runner, "run_site", trap)
    monkeypatch.setattr(telemap.cli.demo.subprocess, "Popen", trap)
    monkeypatch.setattr(telemap.cli.router, "open_session", trap)
    monkeypatch.setattr(telemap.cli.view.subprocess, "Popen", trap)
    monkeypatch.setattr(telemap.cli.experiment.executors, "run_local", trap)
    monkeypatch.setattr(telemap.cli.experiment.executors, "run_ray", trap)
    monkeypatch.delenv("DISPLAY", raising=False)
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)
    work = tmp_path / "work"
    work.mkdir()
    monkeypatch.chdir(work)
    return tmp_path


def _fill(value: str, tmp: Path) -> str:
    file = tmp / "a-file"
    file.write_text("not a directory\n")
    folder = tmp / "a-dir"
    folder.mkdir(exist_ok=True)
    return value.replace("{file}", str(file)).replace("{dir}", str(folder))


@pytest.mark.parametrize(("command", "option"), CASES, ids=[f"{c} {o}" for c, o in CASES])
def test_a_bad_value_gives_exit_2_and_one_line_naming_option_and_value(
    command: str, option: str, traps: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    if (command, option) in KNOWN_GAPS:
        pytest.xfail(KNOWN_GAPS[command, option])
    value = _fill(BAD_FOR.get((command, option), BAD.get(option, "")), traps)
    argv = [command, value] if not option.startswith("-") else [command, option, value]
    if command == "view" and option != "run":
        run = traps / "run"
        run.mkdir()
        (run / "local.rrd").write_bytes(b"")
        argv.insert(1, str(run))
    if command == "certs" and option != "directory":
        argv.insert(1, str(traps / "certs"))
    if command == "experiment" and option != "--out":
        argv += ["--out", "out"]  # required; in work/, which must stay empty
    try:
        code = main(argv)
    except SystemExit as exc:  # the parser's own refusals
        code = exc.code
    err = capsys.readouterr().err
    lines = err.strip().splitlines()
    assert code == 2, err
    assert len(lines) == 1, err
    assert lines[0].startswith(f"telemap {command}: error:"), err
    assert NAMED_AS.get(option, option) in lines[0], err
    assert (repr(value) if value == "" else value) in lines[0], err
    assert list((traps / "work").iterdir()) == [], "a refused command left something behind"


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (
            ["--layer", "none,passivity"],
            "--layer: 'passivity' is not one of none, tdpa",
        ),
        (["--latency", "0ms,fast"], "--latency: cannot read 'fast' as a duration"),
        (["--quick", "--trials", "0"], "--trials: expected an integer >= 1, got 0"),
        (["{sweep}", "--seed", "-1"], "--seed: expected an integer >= 0, got -1"),
        (["--ray", "head:99999"], "--ray 'head:99999': expected auto"),
        (["--out", "{file}/sub"], "--out '{file}/sub': cannot create the directory"),
        (["--out", "{table}"], "--out '{table}': cannot read its trials.parquet"),
    ],
)
def test_experiment_refuses_in_one_line_naming_the_flag_before_writing(
    args: list[str], message: str, traps: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """A flag's value is named as the flag (not as the sweep key it becomes), also with
    --quick or a sweep file; nothing is written, not even --out."""
    sweep = traps / "sweep.toml"
    sweep.write_text('[[grid]]\nlatency = ["0ms"]\n')
    table = traps / "old-out"
    table.mkdir()
    (table / "trials.parquet").write_text("not a table\n")
    (traps / "a-file").write_text("not a directory\n")
    fill = {"{sweep}": str(sweep), "{table}": str(table), "{file}": str(traps / "a-file")}
    argv = ["experiment", *args] + ([] if "--out" in args else ["--out", "out"])
    for key, value in fill.items():
        argv = [a.replace(key, value) for a in argv]
        message = message.replace(key, value)
    try:
        code = main(argv)
    except SystemExit as exc:
        code = exc.code
    err = capsys.readouterr().err
    lines = err.strip().splitlines()
    assert code == 2, err
    assert len(lines) == 1, err
    assert lines[0].startswith(f"telemap experiment: error: {message}"), err
    assert list((traps / "work").iterdir()) == []
    assert sorted(p.name for p in table.iterdir()) == ["trials.parquet"]


@pytest.mark.parametrize(
    ("host", "ok"),
    [("172.16.0.2", True), ("panda.local", True), ("panda_1", True), ("::1", True),
     ("fe80::1%eth0", True), ("999.1.1.1", False), ("1.2.3", False), ("", False),
     ("a b", False), ("tcp/panda", False), ("-panda", False), ("::g", False)],
)  # fmt: skip
def test_a_robot_host_is_an_address_or_a_host_name_by_its_form_alone(host: str, ok: bool) -> None:
    from telemap.robot.errors import RobotError
    from telemap.robot.franka_connect import check_host

    if ok:
        assert check_host(host) == host
    else:
        with pytest.raises(RobotError, match=rf"^--robot-host {re.escape(repr(host))}: not an"):
            check_host(host)


@pytest.mark.parametrize(
    "extra",
    [[], ["--ray", "local"], ["--ray", "auto"], ["--ray", "ray://head:10001"],
     ["--ray", "10.0.0.2:6379"], ["--clock", "realtime", "--seed", "0", "--trials", "1"]],
)  # fmt: skip
def test_experiment_good_values_get_as_far_as_the_trials(extra: list[str], traps: Path) -> None:
    """The checks refuse only bad values: good ones reach the executor (a trap here)."""
    if "--ray" in extra and importlib.util.find_spec("ray") is None:
        pytest.skip("Ray is not installed")
    with pytest.raises(StartedError):
        main(["experiment", "--quick", "--out", "out", *extra])
    assert (traps / "work" / "out").is_dir()


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["demo", "--runs-dir", "{file}"], "--runs-dir '{file}': exists and is not a directory"),
        (["demo", "--runs-dir", "/proc/1/nope"], "--runs-dir '/proc/1/nope/n': cannot create"),
        (["local", "--run-dir", "{file}"], "--run-dir '{file}': exists and is not a directory"),
        (["demo", "--watchdog", "1us"], "got 1 µs"),
        (["demo", "--duration", "1e9"], "less than 1e+07 s"),
        (["demo", "--latency", "-5ms"], "durations cannot be negative"),
        (["local", "--connect", "tcp/999.1.1.1:99999"], "--connect 'tcp/999.1.1.1:99999'"),
        (["remote", "--connect", "tcp/999.1.1.1:7447"], "'999.1.1.1' is not an IPv4 address"),
        (["certs", "{file}"], "DIR '{file}': exists and is not a directory"),
        (["certs", "{file}/sub"], "DIR '{file}/sub': cannot create the directory"),
        (["experiment", "--out", "{file}"], "--out '{file}': exists and is not a directory"),
        # a file nobody can create, even root: the writer process's traceback, then exit 2
        (
            ["local", "--record", "/proc/telemap-x.rrd", "--run-dir", "rd"],
            "--record '/proc/telemap-x.rrd': cannot write it",
        ),
        (
            ["plot-mapping", "--out", "/proc/telemap-x.png", "--no-rrd"],
            "--out '/proc/telemap-x.png': cannot write it",
        ),
    ],
)
def test_once_tracebacks_and_silent_acceptances_are_one_line_as_real_processes(
    args: list[str], message: str, tmp_path: Path
) -> None:
    file = tmp_path / "a-file"
    file.write_text("x\n")
    argv = [a.replace("{file}", str(file)) for a in args]
    if argv[0] == "demo":
        argv += ["--name", "n"]
    env = {k: v for k, v in os.environ.items() if k not in ("DISPLAY", "WAYLAND_DISPLAY")}
    proc = subprocess.run(
        [sys.executable, "-m", "telemap", *argv], env=env, capture_output=True, text=True,
        timeout=120, cwd=tmp_path,
    )  # fmt: skip
    lines = proc.stderr.strip().splitlines()
    assert proc.returncode == 2, proc.stderr
    assert len(lines) == 1, proc.stderr
    assert message.replace("{file}", str(file)) in lines[0]
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a-file"]


def test_stopping_after_the_plan_needs_the_virtual_operator(
    traps: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    code = main(["local", "--stop-after-plan", "5s", "--operator", "none", "--no-record"])
    lines = capsys.readouterr().err.strip().splitlines()
    assert code == 2
    assert len(lines) == 1
    assert "--stop-after-plan needs the virtual operator's plan, not --operator none" in lines[0]


def test_a_scene_whose_objects_are_collinear_is_refused_at_start(tmp_path: Path) -> None:
    from telemap.robot.scene import SCENARIOS, _scene_path

    text = _scene_path(next(iter(SCENARIOS))).read_text()
    scene = tmp_path / "collinear.toml"
    scene.write_text(_make_collinear(text))
    env = {k: v for k, v in os.environ.items() if k not in ("DISPLAY", "WAYLAND_DISPLAY")}
    proc = subprocess.run(
        [sys.executable, "-m", "telemap", "remote", "--scenario", str(scene), "--no-record"],
        env=env, capture_output=True, text=True, timeout=120,
    )  # fmt: skip
    lines = proc.stderr.strip().splitlines()
    assert proc.returncode == 2, proc.stderr
    assert len(lines) == 1, proc.stderr
    assert f"--scenario {str(scene)!r}: its objects give no locally-linear mapping" in lines[0]


def _make_collinear(toml_text: str) -> str:
    """The scene with every local landmark moved onto one line (x = 0.3 + 0.1 k, y = z = 0)."""
    out, k = [], 0
    section = ""
    for line in toml_text.splitlines():
        if line.strip().startswith("["):
            section = line.strip()
        m = re.match(r"^(\s*position_m\s*=\s*)\[.*\]\s*$", line)
        if m and section.startswith("[[local.objects"):
            line = f"{m.group(1)}[{0.3 + 0.1 * k:.2f}, 0.0, 0.1]"
            k += 1
        out.append(line)
    assert k >= 4, "the scene's local objects were not found"
    return "\n".join(out) + "\n"
