"""Where the trials of a sweep run: a local pool of trial processes, or Ray tasks.

Both call :func:`telemap.cli.experiment.trial.run_trial` for each trial and hand its row to
``on_row`` as soon as it is finished, so the rows are the same either way.

- :func:`run_local`: up to ``workers`` trials at once, each in its own process
  (``python -m telemap.cli.experiment.trial``, which starts the router and the two sites).
  Ctrl-C sends SIGINT to every running trial (each stops its sites and exits without a
  row) and starts no new one.
- :func:`run_ray`: each trial is a Ray task (one CPU) that starts its two sites on the
  node it runs on and returns its row. Ctrl-C cancels the tasks (a cancelled task stops its
  sites the same way).
"""

from __future__ import annotations

import importlib.util
import json
import os
import re
import signal
import subprocess
import sys
import threading
from collections.abc import Callable, Sequence
from concurrent.futures import ThreadPoolExecutor, as_completed
from pathlib import Path
from typing import Any

from telemap.errors import ConfigError

OnRow = Callable[[dict[str, Any]], None]
OnError = Callable[[dict[str, Any], str], None]


_RAY_ADDRESS = re.compile(
    r"^(?:ray://)?(?:[A-Za-z0-9](?:[A-Za-z0-9.-]*[A-Za-z0-9])?|\[[0-9A-Fa-f:.]+\]):[0-9]{1,5}$"
)


def check_ray_address(address: str) -> str:
    """Return ``--ray``'s ``address`` if it is ``auto``, ``local``, ``HOST:PORT`` or
    ``ray://HOST:PORT`` and Ray is installed; checked before anything is written.

    Raises:
        ConfigError: One line naming ``--ray``, the value and what is accepted.
    """
    port = address.rpartition(":")[2]
    if address not in ("auto", "local") and not (
        _RAY_ADDRESS.match(address) and 0 < int(port) <= 65535
    ):
        raise ConfigError(
            f"--ray {address!r}: expected auto (the cluster of `ray start`), local (a Ray of "
            "this machine), HOST:PORT or ray://HOST:PORT"
        )
    if importlib.util.find_spec("ray") is None:
        raise ConfigError(
            f"--ray {address}: Ray is not installed; install it with pip install 'telemap[cluster]'"
        )
    return address


def default_workers(clock: str = "lockstep") -> int:
    """Trials run at once by default.

    Lockstep: one per core. A trial is two site processes that wait for each other's frame
    (every tick at 0 ms), so one trial keeps about 1.7 of 2 cores busy; a second one fills
    the rest: ``experiments/fig7.toml --trials 1`` took 157–169 s with two at once against
    197–205 s with one on 2 cores (the same rows). Real time: one per two cores (its loops
    must keep their 1 kHz; on 2 cores, two trials at once made them fall behind and the
    tasks fail, see ``benchmarks/bench_experiment.py``).
    """
    cores = os.cpu_count() or 1
    return cores if clock == "lockstep" else max(1, cores // 2)


def run_local(
    trials: Sequence[dict[str, Any]],
    out_dir: Path,
    record: bool,
    workers: int,
    on_row: OnRow,
    on_error: OnError,
) -> None:
    """Run ``trials`` on this machine, ``workers`` at a time (see the module docstring)."""
    from telemap.cli.processes import child_env

    stopping = threading.Event()
    live: set[subprocess.Popen[str]] = set()
    lock = threading.Lock()
    argv = [sys.executable, "-m", "telemap.cli.experiment.trial", str(out_dir)]
    if record:
        argv.append("--record")

    def one(config: dict[str, Any]) -> dict[str, Any] | None:
        if stopping.is_set():
            return None
        proc = subprocess.Popen(
            argv, stdin=subprocess.PIPE, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
            text=True, env=child_env(), start_new_session=True,
        )  # fmt: skip
        with lock:
            live.add(proc)
        try:
            out, err = proc.communicate(json.dumps(config))
        finally:
            with lock:
                live.discard(proc)
        if proc.returncode == 130 or stopping.is_set():
            return None
        if proc.returncode != 0:
            last = (err.strip().splitlines() or [f"exit code {proc.returncode}"])[-1]
            raise RuntimeError(last)
        return dict(json.loads(out.strip().splitlines()[-1]))

    with ThreadPoolExecutor(max_workers=workers) as pool:
        futures = {pool.submit(one, c): c for c in trials}
        try:
            for fut in as_completed(futures):
                try:
                    row = fut.result()
                except RuntimeError as exc:
                    on_error(futures[fut], str(exc))
                    continue
                if row is not None:
                    on_row(row)
        except KeyboardInterrupt:
            stopping.set()
            for f in futures:
                f.cancel()
            with lock:
                for proc in live:
                    proc.send_signal(signal.SIGINT)
            raise


def _ray_trial(config: dict[str, Any], out_dir: str, record: bool) -> dict[str, Any]:
    from telemap.cli.experiment.trial import run_trial

    return run_trial(config, out_dir, record)


def run_ray(
    trials: Sequence[dict[str, Any]],
    out_dir: Path,
    record: bool,
    address: str,
    on_row: OnRow,
    on_error: OnError,
) -> None:
    """Run ``trials`` as Ray tasks (see the module docstring).

    Args:
        address: ``auto`` (the cluster this machine belongs to, ``ray start``), an address
            ``HOST:PORT`` or ``ray://HOST:10001``, or ``local`` (a Ray instance of this
            machine's cores). An already initialised Ray (``ray.init`` in this process)
            is used as it is.
    """
    try:
        import ray
    except ImportError:
        raise ConfigError(
            "--ray: Ray is not installed; install it with pip install 'telemap[cluster]'"
        ) from None
    if not ray.is_initialized():
        ray.init(address=None if address == "local" else address, log_to_driver=False)
    task = ray.remote(num_cpus=1, max_retries=0)(_ray_trial)
    refs = {task.remote(c, str(out_dir), record): c for c in trials}
    pending = list(refs)
    try:
        while pending:
            ready, pending = ray.wait(pending, num_returns=1)
            try:
                row = ray.get(ready[0])
            except ray.exceptions.RayError as exc:
                on_error(refs[ready[0]], str(exc).strip().splitlines()[-1])
                continue
            on_row(row)
    except KeyboardInterrupt:
        for ref in pending:
            ray.cancel(ref)
        raise
