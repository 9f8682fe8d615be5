"""``telemap view runs/<name>``: open a run's recordings as one recording in Rerun.

Both sites' ``.rrd`` files share a recording id, so the viewer merges them. Where a display
exists the native viewer opens; otherwise Rerun's web viewer is served on localhost and its
URL printed (open it in a browser, e.g. through an SSH tunnel).
"""

from __future__ import annotations

import argparse
import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

from telemap.core.recording.config import has_display
from telemap.errors import ConfigError
from telemap.signals import stop_on_signals


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Options of ``telemap view``."""
    parser.add_argument("run", type=Path, help="a run directory (runs/<name>) or a .rrd file")
    parser.add_argument(
        "--web", action="store_true", help="serve the web viewer even where a display exists"
    )
    parser.add_argument("--web-port", type=int, default=9090, help="HTTP port of the web viewer")
    parser.add_argument("--grpc-port", type=int, default=9876, help="gRPC port serving the data")
    parser.add_argument("--bind", default="127.0.0.1", help="address to serve on")


def recordings_of(run: Path) -> list[Path]:
    """The ``.rrd`` files of a run directory (or the file itself); refuses an empty run."""
    if run.is_file():
        if run.suffix != ".rrd":
            raise ConfigError(f"{run} is not a .rrd file")
        return [run]
    if not run.is_dir():
        raise ConfigError(f"no run at {run} (expected a directory runs/<name> or a .rrd file)")
    files = sorted(run.glob("*.rrd"))
    if not files:
        raise ConfigError(f"{run} holds no .rrd recording")
    return files


def viewer_command(files: list[Path], args: argparse.Namespace) -> list[str]:
    """The ``rerun`` command line that opens ``files`` (native, or web when headless)."""
    exe = shutil.which("rerun") or str(Path(sys.executable).with_name("rerun"))
    cmd = [exe, *map(str, files)]
    if args.web or not has_display():
        cmd += [
            "--web-viewer",
            "--web-viewer-port",
            str(args.web_port),
            "--port",
            str(args.grpc_port),
            "--bind",
            args.bind,
        ]
    return cmd


def run(args: argparse.Namespace) -> int:
    """Open the viewer and wait for it; Ctrl-C stops it."""
    for port in (args.web_port, args.grpc_port):
        if not (0 < port < 65536):
            raise ConfigError(f"port {port} is not in 1..65535")
    files = recordings_of(args.run)
    cmd = viewer_command(files, args)
    web = "--web-viewer" in cmd
    if web:
        grpc = f"rerun+http://{args.bind}:{args.grpc_port}/proxy"
        print(f"telemap view: serving {len(files)} recording(s) of {args.run}", flush=True)
        print(f"telemap view: open http://{args.bind}:{args.web_port}/?url={grpc}", flush=True)
    env = dict(os.environ)
    if web:
        env["BROWSER"] = "true"  # never try to start a browser on a headless machine
    with stop_on_signals() as stop:
        # Its own process group, so that stopping the viewer stops whatever it started too.
        proc = subprocess.Popen(cmd, env=env, start_new_session=True)
        try:
            while proc.poll() is None and not stop.stop:
                time.sleep(0.1)
        finally:
            _stop_group(proc)
    return 0 if stop.stop else int(proc.returncode)


def _stop_group(proc: subprocess.Popen[bytes]) -> None:
    """SIGINT the viewer's process group; SIGKILL it if it is still there after 5 s."""
    for sig, wait_s in ((signal.SIGINT, 5.0), (signal.SIGKILL, 5.0)):
        try:
            os.killpg(proc.pid, sig)
        except ProcessLookupError:
            return
        try:
            proc.wait(timeout=wait_s)
            return
        except subprocess.TimeoutExpired:
            continue
