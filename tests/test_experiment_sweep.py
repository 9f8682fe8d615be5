"""Sweep files and flags of ``telemap experiment``: validation, seeds, keys, statistics."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest

from telemap.cli import main
from telemap.cli.experiment.stats import WALL_CLOCK, cell_stats, write_summary
from telemap.cli.experiment.store import TrialStore
from telemap.cli.experiment.sweep import QUICK, build_sweep, load_sweep
from telemap.core.summary import oscillation_index
from telemap.errors import ConfigError
from telemap.robot.scene import SCENARIOS

ROOT = Path(__file__).resolve().parents[1]


def _run(tmp_path: Path, text: str, capsys: pytest.CaptureFixture[str]) -> tuple[int, str]:
    f = tmp_path / "sweep.toml"
    f.write_text(text)
    code = main(["experiment", str(f), "--out", str(tmp_path / "out")])
    return code, capsys.readouterr().err.strip()


@pytest.mark.parametrize(
    ("text", "key"),
    [
        ('trials = 2\nmapings = ["direct"]\n', "mapings"),
        ('[[grid]]\nmappings = ["directt"]\n', "grid[0].mappings[0]"),
        ('[[grid]]\nlatency = ["20 parsecs"]\n', "grid[0].latency[0]"),
        ('[[grid]]\nscenarios = ["pick"]\n', "grid[0].scenarios[0]"),
        ('[[grid]]\nlatency = ["0ms"]\n[[grid]]\nloss = ["150%"]\n', "grid[1].loss[0]"),
        ('[[grid]]\nlayers = ["passivity"]\n', "grid[0].layers[0]"),
        ('clock = "sundial"\n', "clock"),
        ('until = "dawn"\n', "until"),
        ("trials = 0\n", "trials"),
        ('[time_limit]\npick-and-place = "soon"\n', "time_limit.pick-and-place"),
        ('[[grid]]\nlatency = [["20ms"]]\n', "grid[0].latency[0]"),
        ("trials = [\n", "not valid TOML"),
    ],
)
def test_a_bad_sweep_file_gets_one_error_line_naming_the_key(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], text: str, key: str
) -> None:
    code, err = _run(tmp_path, text, capsys)
    assert code == 2
    assert len(err.splitlines()) == 1, err
    assert key in err
    assert not (tmp_path / "out" / "trials.parquet").exists()


def test_the_layers_and_clocks_that_exist_and_lockstep_is_the_default() -> None:
    assert build_sweep({}).clock == "lockstep"
    assert build_sweep({"clock": "realtime"}).clock == "realtime"
    both = build_sweep({"grid": [{"layers": ["none", "tdpa"]}]})
    assert {t["layer"] for t in both.trials} == {"none", "tdpa"}
    with pytest.raises(ConfigError, match="is not one of none, tdpa"):
        build_sweep({"layers": ["passivity"]})


def test_the_shipped_sweeps_hold_the_papers_grid_and_the_latency_range() -> None:
    fig7 = load_sweep(ROOT / "experiments" / "fig7.toml")
    assert len(fig7.trials) == 200
    pairs = {(t["scenario"], t["mapping"]) for t in fig7.trials}
    assert pairs == {
        ("pick-and-place", "locally-linear"), ("pick-and-place", "diffeomorphic"),
        *((s, m) for s in ("moving-balls", "valves-c1", "valves-c2", "valves-c3")
          for m in ("locally-linear", "direct")),
    }  # fmt: skip
    lat = load_sweep(ROOT / "experiments" / "latency.toml")
    one_way = sorted({t["latency_l2r_ms"] for t in lat.trials})
    assert one_way[0] == 0.0
    assert one_way[-1] == 1000.0  # the plain coupling fails long before; the layer is tried
    assert {t["layer"] for t in lat.trials} == {"none", "tdpa"}
    assert {t["until"] for t in lat.trials} == {"rest"}  # judged at rest, not after the task
    assert {t["until"] for t in fig7.trials} == {"task"}  # the paper's: ends with its task


def test_a_trial_ended_at_rest_is_the_same_run_as_one_ended_after_its_task() -> None:
    """``until`` decides when a trial ends, not what happens before: same seeds, new keys."""
    task = build_sweep(dict(QUICK))
    rest = build_sweep({**QUICK, "until": "rest"})
    assert [t["seed"] for t in task.trials] == [t["seed"] for t in rest.trials]
    assert not {t["key"] for t in task.trials} & {t["key"] for t in rest.trials}


def test_seeds_and_keys_are_derived_from_the_base_seed_cell_and_index() -> None:
    a = build_sweep(dict(QUICK))
    again = build_sweep(dict(QUICK))
    other = build_sweep({**QUICK, "seed": 7})
    assert [t["key"] for t in a.trials] == [t["key"] for t in again.trials]
    assert len({t["seed"] for t in a.trials}) == len(a.trials)
    assert not {t["key"] for t in a.trials} & {t["key"] for t in other.trials}
    assert len(a.cells) == 2
    assert len(a.trials) == 4


def test_per_direction_latencies_make_a_product_of_the_two_directions() -> None:
    s = build_sweep({"grid": [{"latency_l2r": ["10ms", "20ms"], "latency_r2l": ["80ms"]}]})
    assert [(t["latency_l2r_ms"], t["latency_r2l_ms"]) for t in s.trials] == [
        (10.0, 80.0), (20.0, 80.0)
    ]  # fmt: skip
    s = build_sweep({"grid": [{"latency": [["5ms", "50ms"]]}]})
    assert (s.trials[0]["latency_l2r_ms"], s.trials[0]["latency_r2l_ms"]) == (5.0, 50.0)


def _fake_rows() -> list[dict[str, object]]:
    rows = []
    for t in build_sweep({**QUICK, "trials": 3}).trials:
        rng = np.random.default_rng(t["seed"])
        rows.append(dict(t, success=bool(t["trial"] != 1), task_duration_s=float(rng.normal(9, 1)),
                         clutches=0, holds=1, wall_time_s=float(rng.uniform(10, 20)),
                         real_time_factor=0.5))  # fmt: skip
    return rows


def test_summary_json_is_byte_identical_for_the_same_rows_and_has_no_wall_clock(
    tmp_path: Path,
) -> None:
    rows = _fake_rows()
    (tmp_path / "a").mkdir()
    (tmp_path / "b").mkdir()
    a = write_summary(tmp_path / "a", rows, "quick", 0)
    b = write_summary(tmp_path / "b", list(reversed(rows)), "quick", 0)
    assert a.read_bytes() == b.read_bytes()
    text = a.read_text()
    assert not any(w in text for w in WALL_CLOCK)
    cell = next(iter(json.loads(text)["cells"].values()))
    assert cell["trials"] == 3
    assert math.isclose(cell["success_rate"], 2 / 3, rel_tol=1e-6)
    d = cell["metrics"]["task_duration_s"]
    assert d["n"] == 3
    assert d["ci95"] > d["std"] > 0


def test_the_store_keeps_rows_across_reopening_and_skips_a_key_it_has(tmp_path: Path) -> None:
    rows = _fake_rows()
    store = TrialStore(tmp_path)
    for r in rows[:2]:
        store.append(r)
    store.append(rows[0])
    again = TrialStore(tmp_path)
    assert [r["key"] for r in again.rows] == [r["key"] for r in rows[:2]]
    assert rows[1]["key"] in again
    assert rows[2]["key"] not in again
    assert len((tmp_path / "trials.csv").read_text().splitlines()) == 3
    assert cell_stats(again.rows)


def test_the_oscillation_index_is_small_for_slow_motion_and_large_for_a_growing_5hz_one() -> None:
    rate = 100.0
    t = np.arange(0, 20, 1 / rate)
    slow = np.column_stack([np.sin(2 * np.pi * 0.2 * t), np.cos(2 * np.pi * 0.3 * t), 0 * t])
    osc = np.column_stack([np.exp(0.1 * t) * np.sin(2 * np.pi * 5 * t), 0 * t, 0 * t])
    s, o = oscillation_index(slow, rate), oscillation_index(osc, rate)
    assert s["share_above_2hz"] < 0.05
    assert o["share_above_2hz"] > 0.9
    assert o["envelope_growth"] > 2.0
    assert math.isnan(oscillation_index(slow[:10], rate)["share_above_2hz"])


@pytest.mark.parametrize("scenario", sorted(SCENARIOS))
def test_every_shipped_scenario_has_a_time_limit_without_a_sweep_file(scenario: str) -> None:
    """``telemap experiment --scenario free-space`` crashed with a KeyError (no limit)."""
    sweep = build_sweep({"grid": [{"scenarios": [scenario]}]}, "flags")
    assert [t["scenario"] for t in sweep.trials] == [scenario]
    assert all(t["time_limit_s"] > 0 for t in sweep.trials)


def test_every_row_column_is_configuration_identity_wall_clock_or_a_summarised_metric() -> None:
    """The stability columns of the rows were left out of the cell statistics once."""
    from telemap.cli.experiment.stats import CELL_FIELDS, METRICS, ROW_IDENTITY
    from telemap.cli.experiment.trial import row_of

    config = build_sweep({}).trials[0]
    row = row_of(config, {"sites": {}}, 1.0)
    known = set(CELL_FIELDS) | set(ROW_IDENTITY) | set(WALL_CLOCK) | set(METRICS) | {"success"}
    assert set(row) - known == set()
    assert set(METRICS) <= set(row)


def _stats_row(latency_ms: float, unstable: bool, success: bool) -> dict[str, object]:
    config = build_sweep({"latency": [f"{latency_ms:g}ms"]}).trials[0]
    from telemap.cli.experiment.trial import row_of

    row = row_of(config, {"sites": {}}, 1.0)
    row.update(unstable=unstable, success=success)
    return row


def test_the_instability_boundary_is_where_half_the_trials_are_unstable_not_where_they_fail() -> (
    None
):
    from telemap.cli.experiment.report import instability_boundary

    rows = [
        _stats_row(0, unstable=False, success=False),  # fails (free space: never done)
        _stats_row(100, unstable=False, success=True),
        _stats_row(200, unstable=True, success=True),  # unstable although it completes
        _stats_row(400, unstable=True, success=False),
    ]
    cells = cell_stats(rows)
    pts = sorted(
        (float(st["config"]["latency_l2r_ms"]), st) for st in cells.values()
    )  # one line: same scenario, mapping, layer
    assert [st["metrics"]["unstable"]["mean"] for _, st in pts] == [0.0, 0.0, 1.0, 1.0]
    assert instability_boundary(pts) == 200.0
    assert instability_boundary(pts[:2]) is None


def test_a_lockstep_trial_the_wall_clock_ended_is_an_error_not_a_row() -> None:
    """A site stopped on its lockstep timeout (here: its peer was too slow to start) ended
    the run at a moment the wall clock chose; its row would be kept and never run again."""
    from telemap.cli.experiment.trial import wall_clock_failure

    def summary(stopped_by: str, events: list[str]) -> dict:
        sites = {"local": {"timing": {"stopped_by": "peer_stopped"}, "events": []}}
        sites["remote"] = {"timing": {"stopped_by": stopped_by}, "events": events}
        return {"sites": sites}

    late = summary("lockstep_timeout", ["[t=  0.000s] lockstep: the peer did not subscribe"])
    why = wall_clock_failure({"clock": "lockstep"}, late)
    assert why is not None
    assert "remote" in why
    assert "did not subscribe" in why
    # a run that ended as planned, or one on the real-time clock, is a row
    assert wall_clock_failure({"clock": "lockstep"}, summary("duration", [])) is None
    assert wall_clock_failure({"clock": "realtime"}, late) is None
