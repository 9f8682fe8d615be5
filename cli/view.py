"""``telemap view runs/<name>``: open a run's recordings as one recording in Rerun.

Both sites' ``.rrd`` files share a recording id, so the viewer merges them. Where a display
exists the native viewer opens; otherwise Rerun's web viewer is served (on 127.0.0.1 unless
``--bind``) and the one URL to open is printed, with the two ports a remote browser needs
forwarded: the web port (the viewer's page) and the data port (gRPC, the recording). Rerun's
own start-up text (its analytics notice, its INFO lines with a second ``localhost`` URL) is
kept out of the way: only its warnings and errors are passed on.
"""

from __future__ import annotations

import argparse
import ipaddress
import os
import re
import shutil
import signal
import socket
import subprocess
import sys
import threading
import time
from collections import deque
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


_ANSI = re.compile(r"\x1b\[[0-9;]*m")


def web_instructions(run: Path, n_files: int, bind: str, web_port: int, grpc_port: int) -> str:
    """What ``telemap view`` prints in web mode: the URL, and what to forward from afar."""
    wildcard = bind in ("0.0.0.0", "::", "")
    host = socket.gethostname() if wildcard else bind
    url = f"http://{host}:{web_port}/?url=rerun+http://{host}:{grpc_port}/proxy"
    lines = [
        f"telemap view: serving {n_files} recording(s) of {run} (Ctrl-C stops)",
        f"telemap view: open {url}",
    ]
    if wildcard:
        lines.append(
            f"telemap view: reachable on every interface: web port {web_port}, data port "
            f"{grpc_port} (open both in the firewall; use this machine's name or address)"
        )
    else:
        lines.append(
            f"telemap view: from another machine, forward the web port {web_port} and the data "
            f"port {grpc_port}: ssh -L {web_port}:{bind}:{web_port} -L {grpc_port}:{bind}:"
            f"{grpc_port} <this host>, then open the URL above (or serve with --bind 0.0.0.0)"
        )
    return "\n".join(lines)


def _pass_on_warnings(stream: object, tail: deque[str]) -> None:
    """Reader thread: forward Rerun's WARN/ERROR lines to stderr, keep the last lines."""
    for raw in stream:  # type: ignore[attr-defined]
        line = _ANSI.sub("", raw.decode(errors="replace")).rstrip()
        tail.append(line)
        if " WARN " in line or " ERROR " in line or line.startswith(("error", "Error")):
            print(f"rerun: {line}", file=sys.stderr, flush=True)


def run(args: argparse.Namespace) -> int:
    """Open the viewer and wait for it; Ctrl-C stops it."""
    for option, port in (("--web-port", args.web_port), ("--grpc-port", args.grpc_port)):
        if not (0 < port < 65536):
            raise ConfigError(f"{option} {port}: a port must be in 1..65535")
    try:
        ipaddress.ip_address(args.bind)
    except ValueError:
        raise ConfigError(f"--bind {args.bind!r}: expected an IP address, e.g. 127.0.0.1") from None
    files = recordings_of(args.run)
    cmd = viewer_command(files, args)
    web = "--web-viewer" in cmd
    if web:
        text = web_instructions(args.run, len(files), args.bind, args.web_port, args.grpc_port)
        print(text, flush=True)
    env = dict(os.environ)
    env["RERUN_APP_ONLY"] = "true"  # an app started for the user: no analytics notice
    env.setdefault("RUST_LOG", "warn")  # no INFO start-up lines (with a localhost URL)
    if web:
        env["BROWSER"] = "true"  # never try to start a browser on a headless machine
    tail: deque[str] = deque(maxlen=20)
    with stop_on_signals() as stop:
        # Its own process group, so that stopping the viewer stops whatever it started too.
        proc = subprocess.Popen(
            cmd, env=env, start_new_session=True, stdout=subprocess.PIPE, stderr=subprocess.STDOUT
        )
        reader = threading.Thread(target=_pass_on_warnings, args=(proc.stdout, tail), daemon=True)
        reader.start()
        try:
            while proc.poll() is None and not stop.stop:
                time.sleep(0.1)
        finally:
            _stop_group(proc)
            reader.join(timeout=2.0)
    if stop.stop or proc.returncode == 0:
        return 0
    last = "; ".join(line for line in tail if line) or "no output"
    print(f"telemap view: the viewer stopped with code {proc.returncode}: {last}", file=sys.stderr)
    return int(proc.returncode)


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
