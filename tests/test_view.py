"""telemap view: refuses a run with no recording; headless, serves the web viewer on localhost."""

import os
import signal
import subprocess
import sys
import time
import urllib.error
import urllib.request
from pathlib import Path

import numpy as np
import pytest

from telemap.cli import main
from telemap.cli.processes import free_port
from telemap.core.recording import Recorder, RecordingConfig


def test_a_run_without_recordings_is_refused(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    assert main(["view", str(tmp_path)]) == 2
    assert "holds no .rrd" in capsys.readouterr().err
    assert main(["view", str(tmp_path / "missing")]) == 2
    assert "no run at" in capsys.readouterr().err


@pytest.mark.slow
def test_headless_view_serves_the_web_viewer(tmp_path: Path) -> None:
    with Recorder(RecordingConfig(run_id="v", path=tmp_path / "local.rrd"), "local", ()) as rec:
        rec.sample(0.0, [], np.zeros((2, 3)), np.array([1.0, 0, 0, 0]))
    web, grpc = free_port(), free_port()
    env = {k: v for k, v in os.environ.items() if k not in ("DISPLAY", "WAYLAND_DISPLAY")}
    cmd = [sys.executable, "-m", "telemap", "view", str(tmp_path)]
    cmd += ["--web-port", str(web), "--grpc-port", str(grpc)]
    log = tmp_path / "view.log"
    with open(log, "wb") as out:
        proc = subprocess.Popen(cmd, env=env, stdout=out, stderr=subprocess.STDOUT)
    try:
        status = None
        deadline = time.monotonic() + 60
        while time.monotonic() < deadline and proc.poll() is None:
            try:
                with urllib.request.urlopen(f"http://127.0.0.1:{web}/", timeout=2) as r:
                    status = r.status
                    break
            except OSError:
                time.sleep(0.3)
        assert status == 200
    finally:
        proc.send_signal(signal.SIGINT)
        code = proc.wait(timeout=30)
    assert code == 0
    text = log.read_text()
    url = f"http://127.0.0.1:{web}/?url=rerun+http://127.0.0.1:{grpc}/proxy"
    assert sum(url in line for line in text.splitlines()) == 1  # the one URL, once
    assert f"forward the web port {web} and the data port {grpc}" in text
    assert "localhost" not in text  # Rerun's own start-up lines do not bury it
    assert "analytics" not in text.lower()
    with pytest.raises(urllib.error.URLError):  # the viewer is gone with it
        urllib.request.urlopen(f"http://127.0.0.1:{web}/", timeout=2)


def test_a_wildcard_bind_names_the_host_and_both_ports() -> None:
    from telemap.cli.view import web_instructions

    text = web_instructions(Path("runs/x"), 2, "0.0.0.0", 9090, 9876)
    assert "0.0.0.0" not in text.splitlines()[1]  # not an address a browser can open
    assert "web port 9090, data port 9876" in text
    local = web_instructions(Path("runs/x"), 2, "127.0.0.1", 9090, 9876)
    assert "ssh -L 9090:127.0.0.1:9090 -L 9876:127.0.0.1:9876" in local
