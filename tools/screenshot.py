"""Screenshot a run as Rerun's web viewer shows it, in headless Chromium (software rendering).

Serves the run with ``telemap view --web`` on free loopback ports, opens the printed URL in
headless Chromium (WebGL through SwiftShader, no GPU), waits for the viewer to load the
recording, and saves a PNG (palette-quantised with Pillow when ``--colors`` is given, to
keep it small). Not a test: it needs Chromium (``apt-get install -y chromium``), which CI
may not have.

Chromium is driven through the DevTools protocol over ``--remote-debugging-pipe``
(NUL-separated JSON on file descriptors 3 and 4): no WebSocket client needed.

Usage::

    telemap demo --scenario pick-and-place --duration 12s --name shot
    python tools/screenshot.py runs/shot docs/screenshot-demo.png --colors 128
"""

from __future__ import annotations

import argparse
import contextlib
import json
import os
import shutil
import signal
import subprocess
import sys
import tempfile
import time
import urllib.request
from pathlib import Path
from typing import Any

from telemap.cli.processes import free_port
from telemap.errors import ConfigError


class DevTools:
    """A minimal DevTools-protocol client over Chromium's ``--remote-debugging-pipe``."""

    def __init__(self, chromium: str, size: tuple[int, int], profile: str) -> None:
        to_child_r, self._to_child = os.pipe()
        self._from_child, from_child_w = os.pipe()

        def fds() -> None:  # the child reads commands on fd 3 and answers on fd 4
            os.dup2(to_child_r, 3)
            os.dup2(from_child_w, 4)

        cmd = [
            chromium, "--headless=new", "--no-sandbox", "--use-angle=swiftshader",
            "--enable-unsafe-swiftshader", "--ignore-gpu-blocklist", "--hide-scrollbars",
            f"--window-size={size[0]},{size[1]}", f"--user-data-dir={profile}",
            "--no-first-run", "--remote-debugging-pipe", "about:blank",
        ]  # fmt: skip
        self.proc = subprocess.Popen(
            cmd,
            preexec_fn=fds,
            pass_fds=(3, 4, to_child_r, from_child_w),  # 3, 4: kept after the dup2
            stdout=subprocess.DEVNULL,
            stderr=subprocess.DEVNULL,
        )
        os.close(to_child_r)
        os.close(from_child_w)
        self._buf = b""
        self._id = 0
        self.session: str | None = None

    def call(self, method: str, **params: Any) -> dict[str, Any]:
        """Send one command (to the attached page, if any) and return its result."""
        self._id += 1
        msg: dict[str, Any] = {"id": self._id, "method": method, "params": params}
        if self.session is not None and not method.startswith(("Target.", "Browser.")):
            msg["sessionId"] = self.session
        os.write(self._to_child, json.dumps(msg).encode() + b"\0")
        while True:
            while b"\0" not in self._buf:
                chunk = os.read(self._from_child, 1 << 20)
                if not chunk:
                    raise ConfigError(f"chromium closed the DevTools pipe during {method}")
                self._buf += chunk
            raw, self._buf = self._buf.split(b"\0", 1)
            reply = json.loads(raw)
            if reply.get("id") == self._id:
                if "error" in reply:
                    raise ConfigError(f"chromium: {method}: {reply['error']}")
                return dict(reply.get("result", {}))

    def close(self) -> None:
        with contextlib.suppress(ConfigError, OSError):
            self.call("Browser.close")
        try:
            self.proc.wait(timeout=10)
        except subprocess.TimeoutExpired:
            self.proc.kill()
            self.proc.wait()
        os.close(self._to_child)
        os.close(self._from_child)


def serve(run: Path, web: int, grpc: int, log: Path) -> tuple[subprocess.Popen[bytes], str]:
    """Start ``telemap view --web`` on free ports; returns it and the URL it printed."""
    cmd = [sys.executable, "-m", "telemap", "view", str(run), "--web"]
    cmd += ["--web-port", str(web), "--grpc-port", str(grpc)]
    with open(log, "wb") as out:
        proc = subprocess.Popen(cmd, stdout=out, stderr=subprocess.STDOUT)
    deadline = time.monotonic() + 60
    while time.monotonic() < deadline and proc.poll() is None:
        try:
            with urllib.request.urlopen(f"http://127.0.0.1:{web}/", timeout=2):
                break
        except OSError:
            time.sleep(0.3)
    else:
        proc.kill()
        raise ConfigError(f"telemap view did not serve; its output:\n{log.read_text()}")
    urls = [w for w in log.read_text().split() if w.startswith("http://") and "?url=" in w]
    if not urls:
        proc.kill()
        raise ConfigError(f"telemap view printed no URL; its output:\n{log.read_text()}")
    return proc, urls[0]


def main(run: Path, out: Path, wait_s: float, size: tuple[int, int], colors: int) -> None:
    """Serve ``run``, open it in headless Chromium, wait ``wait_s`` [s], save ``out``."""
    chromium = shutil.which("chromium") or shutil.which("chromium-browser")
    if chromium is None:
        raise ConfigError("no chromium on PATH (apt-get install -y chromium)")
    with tempfile.TemporaryDirectory() as tmp:
        view, url = serve(run, free_port(), free_port(), Path(tmp) / "view.log")
        print(f"screenshot: {url}", flush=True)
        browser = DevTools(chromium, size, str(Path(tmp) / "profile"))
        try:
            page = next(
                t for t in browser.call("Target.getTargets")["targetInfos"] if t["type"] == "page"
            )
            target = page["targetId"]
            browser.session = browser.call("Target.attachToTarget", targetId=target, flatten=True)[
                "sessionId"
            ]
            browser.call("Page.enable")
            browser.call(
                "Emulation.setDeviceMetricsOverride",
                width=size[0], height=size[1], deviceScaleFactor=1, mobile=False,
            )  # fmt: skip
            browser.call("Page.navigate", url=url)
            time.sleep(wait_s)  # the wasm viewer loads, then streams the recording
            png = browser.call("Page.captureScreenshot", format="png")["data"]
        finally:
            browser.close()
            view.send_signal(signal.SIGINT)
            view.wait(timeout=30)
    import base64

    data = base64.b64decode(png)
    out.parent.mkdir(parents=True, exist_ok=True)
    if colors:
        import io

        from PIL import Image

        img = Image.open(io.BytesIO(data)).convert("RGB").quantize(colors=colors)
        img.save(out, optimize=True)
    else:
        out.write_bytes(data)
    print(f"screenshot: {out} ({out.stat().st_size // 1024} KB)", flush=True)


if __name__ == "__main__":
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("run", type=Path, help="a run directory (runs/<name>) or a .rrd file")
    ap.add_argument("out", type=Path, help="PNG file to write")
    ap.add_argument("--wait", type=float, default=45.0, help="seconds to let the viewer load")
    ap.add_argument("--size", default="1280x900", help="window size WxH in pixels")
    ap.add_argument("--colors", type=int, default=0, help="quantise to N colours (0: no)")
    a = ap.parse_args()
    try:
        w, h = (int(v) for v in a.size.lower().split("x"))
        main(a.run, a.out, a.wait, (w, h), a.colors)
    except (ConfigError, ValueError) as exc:
        print(f"screenshot: {exc}", file=sys.stderr)
        sys.exit(2)
