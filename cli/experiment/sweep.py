"""A sweep: the grid of trial configurations of ``telemap experiment``, from TOML or flags.

A sweep file (``experiments/*.toml``) has top-level settings and one or more ``[[grid]]``
tables; each grid is the product of its axes, the sweep is the union of its grids, and an
axis missing from a grid takes the top-level value (or the default)::

    name = "latency"          # what the report calls it
    clock = "lockstep"        # the default: deterministic; or "realtime" (wall clock)
    trials = 20               # trials (seeds) per cell
    seed = 0                  # base seed: trial i of a cell gets a seed derived from it
    settle = "1s"             # a trial ends this long after its task completed ...
    until = "task"            # ... or "rest": once its arms were left alone long enough
                              # for the rest verdict to decide (telemap.core.summary.rest_run_s
                              # after the operator's plan ended, at the cell's round trip)
    watchdog = "50ms"
    jitter_dist = "uniform"   # or "normal"
    [time_limit]              # per scenario; a task not done by then is a failure
    pick-and-place = "40s"

    [[grid]]
    scenarios = ["pick-and-place"]
    mappings = ["locally-linear", "diffeomorphic"]
    latency = ["0ms", "50ms", ["20ms", "80ms"]]  # one-way; a pair is [l2r, r2l]
    latency_l2r = ["10ms"]    # optional, per direction (product with latency_r2l)
    jitter = ["0ms"]
    loss = ["0%"]
    layers = ["none", "tdpa"] # the stability layer: none, or time domain passivity

Every value is validated here, before any trial starts; a bad one raises
:class:`~telemap.errors.ConfigError` with one line naming its key.
"""

from __future__ import annotations

import hashlib
import itertools
import json
import sys
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from telemap.core.passivity import MODES as PASSIVITY_MODES
from telemap.errors import ConfigError
from telemap.robot.scene import SCENARIOS
from telemap.units import parse_duration_s, parse_fraction

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover
    import tomli as tomllib

MAPPINGS = ("locally-linear", "diffeomorphic", "direct")
LAYERS = PASSIVITY_MODES
"""The stability layers (a trial's ``--passivity``, :mod:`telemap.core.passivity`)."""
FUTURE_LAYERS: tuple[str, ...] = ()
"""Refused as not available yet: the generic name; the layer that exists is ``tdpa``."""
SCENARIO_NAMES = tuple(sorted(SCENARIOS))
CLOCKS = ("lockstep", "realtime")
FUTURE_CLOCKS: tuple[str, ...] = ()
DEFAULT_TIME_LIMIT_S = {
    "pick-and-place": 40.0,
    "moving-balls": 90.0,
    "valves-c1": 90.0,
    "valves-c2": 90.0,
    "valves-c3": 90.0,
    "free-space": 10.0,
}
"""A task not done after this much simulated time [s] is a failure (about twice the
locally linear mapping's time at 20 ms). The free-space case is never "done" (one reach,
then the hand lets go): its trials run for this long, for the stability columns."""

AXES = (
    "scenarios",
    "mappings",
    "latency",
    "latency_l2r",
    "latency_r2l",
    "jitter",
    "loss",
    "layers",
)
SETTINGS = (
    "name", "clock", "trials", "seed", "settle", "until", "watchdog", "jitter_dist",
    "time_limit",
)  # fmt: skip
UNTIL = ("task", "rest")
"""When a trial ends (the ``until`` setting): ``settle`` after its task completed, or once its
arms were left alone long enough for the rest verdict (both: or at the time limit)."""
DEFAULTS: dict[str, Any] = {
    "name": "sweep",
    "clock": "lockstep",
    "trials": 1,
    "seed": 0,
    "settle": "1s",
    "until": "task",
    "watchdog": "50ms",
    "jitter_dist": "uniform",
    "scenarios": ["pick-and-place"],
    "mappings": ["locally-linear"],
    "latency": ["0ms"],
    "jitter": ["0ms"],
    "loss": ["0%"],
    "layers": ["none"],
}
QUICK: dict[str, Any] = {
    "name": "quick",
    "trials": 2,
    "time_limit": {"pick-and-place": "20s"},
    "grid": [{"scenarios": ["pick-and-place"], "latency": ["0ms", "50ms"]}],
}
"""``--quick``: one scenario, two latencies, two trials each, 20 s time limit (the task
takes about 9 s)."""


def _ms(value: Any, key: str) -> float:
    """A duration [ms], rounded to µs so equal settings hash equal."""
    return round(parse_duration_s(value, default_unit="ms", name=key) * 1e3, 3)


def _list(value: Any, key: str) -> list[Any]:
    if not isinstance(value, list) or not value:
        raise ConfigError(f"{key}: expected a non-empty list, got {value!r}")
    return value


def _choice(value: Any, key: str, allowed: tuple[str, ...], future: tuple[str, ...] = ()) -> str:
    if value in future:
        raise ConfigError(f"{key}: {value!r} is not available yet; use {', '.join(allowed)}")
    if value not in allowed:
        raise ConfigError(f"{key}: {value!r} is not one of {', '.join(allowed + future)}")
    return str(value)


def _each(grid: dict[str, Any], axis: str, key: str, parse: Any) -> list[Any]:
    """Parse every value of a grid's axis, each error naming ``grid[i].axis[j]``."""
    return [
        parse(v, f"{key}.{axis}[{j}]") for j, v in enumerate(_list(grid[axis], f"{key}.{axis}"))
    ]


def _int(value: Any, key: str, lo: int) -> int:
    if isinstance(value, bool) or not isinstance(value, int) or value < lo:
        raise ConfigError(f"{key}: expected an integer >= {lo}, got {value!r}")
    return value


AXIS_VALUE: dict[str, Callable[[Any, str], Any]] = {
    "scenarios": lambda v, k: _choice(v, k, SCENARIO_NAMES),
    "mappings": lambda v, k: _choice(v, k, MAPPINGS),
    "latency": _ms,
    "latency_l2r": _ms,
    "latency_r2l": _ms,
    "jitter": _ms,
    "loss": lambda v, k: round(parse_fraction(v, name=k), 6),
    "layers": lambda v, k: _choice(v, k, LAYERS, FUTURE_LAYERS),
}
"""How one value of each axis is read: ``parse(value, key)``, the error naming ``key``
(``grid[0].mappings[1]`` in a file, the flag ``--mapping`` on the command line)."""
SETTING_VALUE: dict[str, Callable[[Any, str], Any]] = {
    "clock": lambda v, k: _choice(v, k, CLOCKS, FUTURE_CLOCKS),
    "trials": lambda v, k: _int(v, k, 1),
    "seed": lambda v, k: _int(v, k, 0),
}
"""How the top-level settings a flag can override are read (as :data:`AXIS_VALUE`)."""


@dataclass(frozen=True)
class Sweep:
    """A validated sweep: its settings and every trial configuration.

    Attributes:
        name: What the report calls the sweep.
        clock: ``"lockstep"`` (control ticks in step: same seeds, same rows, whatever the
            load) or ``"realtime"`` (the wall clock, as a live session runs).
        base_seed: The seed every trial's seed is derived from.
        trials: The trial configurations (plain dicts, see :func:`trial_config`), in order.
    """

    name: str
    clock: str
    base_seed: int
    trials: tuple[dict[str, Any], ...]

    @property
    def cells(self) -> list[str]:
        """The cell names, in sweep order."""
        return list(dict.fromkeys(t["cell"] for t in self.trials))


def canonical(obj: Any) -> str:
    """The canonical JSON of ``obj`` (sorted keys, no spaces): what hashes are taken of."""
    return json.dumps(obj, sort_keys=True, separators=(",", ":"))


def digest(obj: Any, n: int = 16) -> str:
    """The first ``n`` hex digits of the SHA-256 of ``canonical(obj)``."""
    return hashlib.sha256(canonical(obj).encode()).hexdigest()[:n]


def cell_name(cell: dict[str, Any]) -> str:
    """A readable, file-system-safe name of a cell (unique within a sweep)."""
    lat = f"{cell['latency_l2r_ms']:g}"
    if cell["latency_r2l_ms"] != cell["latency_l2r_ms"]:
        lat += f"-{cell['latency_r2l_ms']:g}"
    return (
        f"{cell['scenario']}_{cell['mapping']}_lat{lat}ms_jit{cell['jitter_ms']:g}ms"
        f"_loss{cell['loss'] * 100:g}_{cell['layer']}"
    )


def trial_config(cell: dict[str, Any], base_seed: int, index: int) -> dict[str, Any]:
    """The full configuration of trial ``index`` of ``cell``: seed, cell name and key.

    The seed is derived from the base seed, the cell and the index; the key is a hash of
    everything (so a changed setting or seed is a new trial, a finished one is skipped).
    The seed leaves out ``until``: when a trial ends does not change what happens before,
    so the same trial ended after its task or after its rest window is the same run.
    """
    drawn = {k: v for k, v in cell.items() if k != "until"}
    seed = int(digest({"base_seed": base_seed, "cell": drawn, "trial": index}, 8), 16) % (2**31)
    config = dict(cell, trial=index, seed=seed)
    config["cell"] = cell_name(cell)
    config["key"] = digest(config)
    return config


def _latencies(grid: dict[str, Any], key: str) -> list[tuple[float, float]]:
    pairs: list[tuple[float, float]] = []
    if "latency_l2r" in grid or "latency_r2l" in grid:
        both = [_ms(v, f"{key}.latency[0]") for v in grid.get("latency", ["0ms"])[:1]]
        l2r = [_ms(v, f"{key}.latency_l2r[{i}]") for i, v in
               enumerate(_list(grid.get("latency_l2r", both), f"{key}.latency_l2r"))]  # fmt: skip
        r2l = [_ms(v, f"{key}.latency_r2l[{i}]") for i, v in
               enumerate(_list(grid.get("latency_r2l", both), f"{key}.latency_r2l"))]  # fmt: skip
        return list(itertools.product(l2r, r2l))
    for i, v in enumerate(_list(grid["latency"], f"{key}.latency")):
        k = f"{key}.latency[{i}]"
        if isinstance(v, list):
            if len(v) != 2:
                raise ConfigError(f"{k}: a pair is [local→remote, remote→local], got {v!r}")
            pairs.append((_ms(v[0], k), _ms(v[1], k)))
        else:
            pairs.append((_ms(v, k), _ms(v, k)))
    return pairs


def build_sweep(data: dict[str, Any], source: str = "sweep") -> Sweep:
    """Validate a sweep given as a dict (a parsed TOML file, or built from flags).

    Raises:
        ConfigError: One line naming the bad key, e.g. ``sweep.toml: grid[1].mappings[0]:
            'directt' is not one of locally-linear, diffeomorphic, direct``.
    """
    try:
        return _build(data)
    except ConfigError as exc:
        raise ConfigError(f"{source}: {exc}") from None


def _build(data: dict[str, Any]) -> Sweep:
    for k in data:
        if k not in SETTINGS + AXES + ("grid",):
            raise ConfigError(f"{k}: unknown key (known: {', '.join(SETTINGS + AXES + ('grid',))})")
    top = {**DEFAULTS, **data}
    clock = SETTING_VALUE["clock"](top["clock"], "clock")
    if not isinstance(top["name"], str) or not top["name"]:
        raise ConfigError(f"name: expected a non-empty string, got {top['name']!r}")
    n_trials = SETTING_VALUE["trials"](top["trials"], "trials")
    base_seed = SETTING_VALUE["seed"](top["seed"], "seed")
    settle_s = parse_duration_s(top["settle"], name="settle")
    until = _choice(top["until"], "until", UNTIL)
    watchdog_ms = _ms(top["watchdog"], "watchdog")
    jitter_dist = _choice(top["jitter_dist"], "jitter_dist", ("uniform", "normal"))
    limits = dict(DEFAULT_TIME_LIMIT_S)
    tl = top.get("time_limit", {})
    if not isinstance(tl, dict):
        raise ConfigError(f"time_limit: expected a table of scenario = duration, got {tl!r}")
    for scn, v in tl.items():
        _choice(scn, f"time_limit.{scn}", SCENARIO_NAMES)
        limits[scn] = parse_duration_s(v, name=f"time_limit.{scn}")
        if limits[scn] <= 0:
            raise ConfigError(f"time_limit.{scn}: must be positive, got {v!r}")
    grids = data.get("grid", [{}])
    if not isinstance(grids, list) or not grids:
        raise ConfigError("grid: expected one or more [[grid]] tables")
    trials: list[dict[str, Any]] = []
    seen: set[str] = set()
    for g_i, grid_in in enumerate(grids):
        key = f"grid[{g_i}]"
        if not isinstance(grid_in, dict):
            raise ConfigError(f"{key}: expected a table, got {grid_in!r}")
        for k in grid_in:
            if k not in AXES:
                raise ConfigError(f"{key}.{k}: unknown key (known: {', '.join(AXES)})")
        grid = {a: top[a] for a in AXES if a in top}
        if "latency_l2r" in grid_in or "latency_r2l" in grid_in:
            grid.pop("latency_l2r", None)
            grid.pop("latency_r2l", None)
        grid.update(grid_in)
        scenarios, mappings, jitters, losses, layers = (
            _each(grid, axis, key, AXIS_VALUE[axis])
            for axis in ("scenarios", "mappings", "jitter", "loss", "layers")
        )
        for scn, mp, (l2r, r2l), jit, loss, layer in itertools.product(
            scenarios, mappings, _latencies(grid, key), jitters, losses, layers
        ):
            cell = {
                "scenario": scn, "mapping": mp, "latency_l2r_ms": l2r, "latency_r2l_ms": r2l,
                "jitter_ms": jit, "jitter_dist": jitter_dist, "loss": loss, "layer": layer,
                "clock": clock, "time_limit_s": limits[scn], "settle_s": settle_s,
                "until": until, "watchdog_ms": watchdog_ms,
            }  # fmt: skip
            name = cell_name(cell)
            if name in seen:
                continue  # the same cell in two grids runs once
            seen.add(name)
            trials.extend(trial_config(cell, base_seed, i) for i in range(n_trials))
    return Sweep(name=top["name"], clock=clock, base_seed=base_seed, trials=tuple(trials))


def load_sweep(path: Path, overrides: dict[str, Any] | None = None) -> Sweep:
    """Read and validate a sweep file; ``overrides`` replace its top-level settings."""
    try:
        data = tomllib.loads(path.read_text())
    except OSError as exc:
        raise ConfigError(f"sweep file {str(path)!r}: cannot read it ({exc.strerror})") from None
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"{path}: not valid TOML ({exc})") from None
    data.update(overrides or {})
    return build_sweep(data, str(path))
