"""The sites' and the demo's command lines: complete --help, one clear line per bad value."""

from __future__ import annotations

import os
import subprocess
import sys

import pytest

from telemap.cli import main


def _run(*args: str) -> subprocess.CompletedProcess[str]:
    env = {k: v for k, v in os.environ.items() if k not in ("DISPLAY", "WAYLAND_DISPLAY")}
    return subprocess.run(
        [sys.executable, "-m", "telemap", *args], env=env, capture_output=True, text=True,
        timeout=120,
    )  # fmt: skip


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["demo", "--latency", "fast"], "--latency: cannot read 'fast' as a duration"),
        (["demo", "--duration", "0"], "--duration '0': must be more than 0"),
        (["demo", "--duration", "1e9"], "--duration '1e9': must be more than 0 and less than"),
        (
            ["demo", "--watchdog", "1us"],
            "--watchdog '1us': must be in [2 ticks (2 ms), 10 s], got 1 µs",
        ),
        (["demo", "--latency", "-5ms"], "--latency: '-5ms' is negative"),
        (["demo", "--outage", "300ms"], "--outage '300ms': expected DURATION/PERIOD"),
        (["demo", "--loss-l2r", "150%"], "--loss-l2r: '150%' is outside [0, 1]"),
        (["demo", "--name", "../escape"], "--name '../escape': use a plain directory name"),
        (["demo", "--spawn-viewer"], "--spawn-viewer needs a display"),
        (["local", "--watchdog", "0.1ms"], "--watchdog '0.1ms': must be in [2 ticks (2 ms), 10 s]"),
        (["local", "--connect", "tcp/999.1.1.1:99999"], "--connect 'tcp/999.1.1.1:99999'"),
        (["local", "--rate", "5"], "--rate must be in [10, 10000] Hz"),
        (["local", "--threshold", "wide"], "--threshold: cannot read 'wide' as a length"),
        (["local", "--spawn-viewer"], "--spawn-viewer needs a display"),
        (["remote", "--scenario", "/no/such/scene.toml"], "/no/such/scene.toml"),
        (["local", "--operator", "viewer", "--no-record"], "no display"),
        (["remote", "--connect", "carrier-pigeon"], "carrier-pigeon"),
        (["remote", "--latency=-3ms"], "latency"),
    ],
)
def test_bad_values_get_one_clear_line(args: list[str], message: str) -> None:
    proc = _run(*args)
    assert proc.returncode == 2, proc.stderr
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1, proc.stderr  # no traceback
    assert lines[0].startswith(f"telemap {args[0]}: error:")
    assert message in lines[0]


@pytest.mark.parametrize("command", ["demo", "local", "remote"])
def test_help_names_every_option(command: str, capsys: pytest.CaptureFixture[str]) -> None:
    with pytest.raises(SystemExit) as exc:
        main([command, "--help"])
    assert exc.value.code == 0
    out = capsys.readouterr().out
    common = ["--scenario", "--mapping", "--duration", "--seed", "--latency", "--jitter",
              "--loss", "--session"]  # fmt: skip
    site = ["--connect", "--listen", "--mode", "--config", "--watchdog", "--run-dir",
            "--record", "--connect-viewer", "--spawn-viewer", "--outage",
            "--threshold", "--realtime"]  # fmt: skip
    demo = ["--record", "--spawn-viewer", "--connect", "--name", "--latency-l2r", "--loss-r2l",
            "--realtime"]  # fmt: skip
    for option in common + (demo if command == "demo" else site):
        assert option in out, option


def test_unknown_choices_are_refused_by_the_parser() -> None:
    proc = _run("demo", "--scenario", "juggling")
    assert proc.returncode == 2
    assert "invalid choice: 'juggling'" in proc.stderr
