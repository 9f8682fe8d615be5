"""Figures (matplotlib PNG) and ``DIR/report.md`` / ``report.html`` of a sweep.

- The paper's Fig. 7: task duration by mapping per scenario (at the sweep's lowest
  latency of each), bars = mean over the successful trials, error bars = one standard
  deviation (as the paper's), with the paper's reading next to ours.
- Latency curves: success rate, task duration, RMS tracking error, the position drift
  left at the end (the remote's distance to the mapped local pose at its last engaged
  tick), the time the arms took to stop ringing once left alone (``rest_settle_s``, into
  the rest window, the slower site; trials that came to rest), peak coupling force,
  stability index (the larger of the two sites') and the energy the channel generated
  against the one-way latency (mean of the two directions), a line per scenario, mapping
  and layer; the instability boundary of a line (a dotted vertical line) is the lowest
  latency at which at least half of its trials are ``unstable`` by the documented rule of
  :func:`telemap.core.summary.stability_object` (whether the arms come to rest once the
  operator stopped driving, :func:`telemap.core.summary.rest_verdict`; without such a
  window the oscillation index with its envelope's growth; or the channel's energy). A
  task that fails is not by itself unstable (the free-space case is never "done"): the
  success curve shows that apart.
- The paper's Table 1 measured now (the paper's five objects), and its Figure 3 as a
  planar slice at the objects' mean height beside the 3-D view.

The report is written as a list of blocks rendered twice, to Markdown and to HTML.
"""

from __future__ import annotations

import html
import math
import time
from pathlib import Path
from typing import Any

import numpy as np

from telemap.cli.experiment.stats import cell_stats

SCENARIO_LABELS = {
    "pick-and-place": "A",
    "moving-balls": "B",
    "valves-c1": "C1",
    "valves-c2": "C2",
    "valves-c3": "C3",
}
PAPER_FIG7 = (
    "the locally linear mapping takes less time than the others in all five settings "
    "(better efficiency: the user never suspends the teleoperation), and the direct "
    "mapping mostly has the bigger standard deviation (more clutching phases)"
)
PAPER_TABLE1 = {
    "learning": ("0", "558 ms"),
    "forward": ("1 ms", "3 ms"),
    "backward": ("1 ms", "25 ms"),
    "error": ("0", "2.7 mm"),
}

Block = tuple[Any, ...]


def _plt() -> Any:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _m(stats: dict[str, Any], metric: str, what: str = "mean") -> float:
    v = stats["metrics"][metric][what]
    return math.nan if v is None else float(v)


def _fmt(x: float, scale: float = 1.0, digits: int = 2) -> str:
    return "n/a" if not math.isfinite(x) else f"{x * scale:.{digits}f}"


def _one_way(cfg: dict[str, Any]) -> float:
    return (cfg["latency_l2r_ms"] + cfg["latency_r2l_ms"]) / 2.0


def fig7(cells: dict[str, Any], fig_dir: Path) -> tuple[list[Block], bool]:
    """The Fig. 7 blocks; the figure is drawn when some scenario has a successful trial."""
    lowest: dict[tuple[str, str], tuple[float, str]] = {}
    for name, st in cells.items():
        cfg = st["config"]
        k = (cfg["scenario"], cfg["mapping"])
        lat = _one_way(cfg)
        if k not in lowest or lat < lowest[k][0]:
            lowest[k] = (lat, name)
    scenarios = [s for s in SCENARIO_LABELS if any(k[0] == s for k in lowest)]
    if not scenarios:
        return [], False
    plt = _plt()
    fig, ax = plt.subplots(figsize=(8, 4))
    mappings = sorted({k[1] for k in lowest})
    width = 0.8 / len(mappings)
    rows, reading = [], []
    for j, mp in enumerate(mappings):
        xs, ys, es = [], [], []
        for i, scn in enumerate(scenarios):
            if (scn, mp) not in lowest:
                continue
            lat, name = lowest[(scn, mp)]
            st = cells[name]
            mean, std = _m(st, "task_duration_s"), _m(st, "task_duration_s", "std")
            xs.append(i + (j - (len(mappings) - 1) / 2) * width)
            ys.append(mean)
            es.append(0.0 if math.isnan(std) else std)
            rows.append([
                SCENARIO_LABELS[scn], mp, f"{lat:g}", str(st["trials"]),
                f"{st['success_rate'] * 100:.0f} %", _fmt(mean), _fmt(std),
                _fmt(_m(st, "task_duration_s", "ci95")), _fmt(_m(st, "clutches"), digits=1),
            ])  # fmt: skip
        ax.bar(xs, ys, width, yerr=es, capsize=3, label=mp)
    ax.set_xticks(range(len(scenarios)), [SCENARIO_LABELS[s] for s in scenarios])
    ax.set_ylabel("task duration [s of sim time]")
    ax.set_title("Fig. 7: task duration by mapping (mean ± std over successful trials)")
    ax.legend()
    fig.tight_layout()
    fig.savefig(fig_dir / "fig7.png", dpi=110)
    plt.close(fig)
    for scn in scenarios:
        got = {mp: cells[lowest[(scn, mp)][1]] for mp in mappings if (scn, mp) in lowest}
        means = {mp: _m(st, "task_duration_s") for mp, st in got.items()}
        finite = {mp: v for mp, v in means.items() if math.isfinite(v)}
        if len(finite) < 2:
            reading.append(f"{SCENARIO_LABELS[scn]}: too few successful trials to compare")
            continue
        best = min(finite, key=lambda mp: finite[mp])
        stds = {mp: _m(st, "task_duration_s", "std") for mp, st in got.items()}
        spread = max((mp for mp in stds if math.isfinite(stds[mp])), key=lambda mp: stds[mp],
                     default="n/a")  # fmt: skip
        reading.append(
            f"{SCENARIO_LABELS[scn]}: fastest {best} ({finite[best]:.2f} s), "
            f"largest standard deviation {spread}"
        )
    blocks: list[Block] = [
        ("h", 2, "The paper's Fig. 7: task duration by mapping"),
        ("img", "figures/fig7.png", "Fig. 7"),
        ("p", f"The paper's reading: {PAPER_FIG7}."),
        ("p", "Ours (virtual operator; the clock is stated above): " + "; ".join(reading) + "."),
        ("table", ["setting", "mapping", "one-way latency [ms]", "trials", "success",
                   "duration mean [s]", "std [s]", "95 % CI ± [s]", "clutches"], rows),
    ]  # fmt: skip
    return blocks, True


CURVES = (
    ("success", "success rate", 1.0),
    ("task_duration_s", "task duration [s]", 1.0),
    ("tracking_error_rms_m", "RMS tracking error [mm]", 1e3),
    ("drift_m", "drift at the end [mm]", 1e3),
    ("rest_settle_s", "time to rest [s]", 1.0),
    ("coupling_force_peak_n", "peak coupling force [N]", 1.0),
    ("stability_index", "stability index (larger site)", 1.0),
    ("channel_generated_j", "channel generated [J]", 1.0),
)
UNSTABLE_SHARE = 0.5
"""A latency is past a line's instability boundary when this share of its trials is unstable."""


def _metric(st: dict[str, Any], metric: str, what: str = "mean") -> float:
    if metric == "stability_index":  # the larger of the two sites' (their means)
        return max(_m(st, f"stability_index_{s}", what) for s in ("local", "remote"))
    return _m(st, metric, what)


def instability_boundary(pts: list[tuple[float, dict[str, Any]]]) -> float | None:
    """The lowest latency of a line whose unstable share is at least :data:`UNSTABLE_SHARE`."""
    return next((lat for lat, st in pts if _m(st, "unstable") >= UNSTABLE_SHARE), None)


def latency_curves(cells: dict[str, Any], fig_dir: Path) -> list[Block]:
    """The latency-curve blocks (only lines with at least two latencies are drawn)."""
    lines: dict[tuple[str, str, str], list[tuple[float, dict[str, Any]]]] = {}
    for st in cells.values():
        cfg = st["config"]
        k = (cfg["scenario"], cfg["mapping"], cfg["layer"])
        lines.setdefault(k, []).append((_one_way(cfg), st))
    lines = {k: sorted(v, key=lambda p: p[0]) for k, v in lines.items() if len(v) > 1}
    if not lines:
        return []
    plt = _plt()
    fig, axes = plt.subplots(1, len(CURVES), figsize=(4 * len(CURVES), 3.6))
    rows, bounds = [], []
    for c, (key, pts) in enumerate(sorted(lines.items())):
        color = f"C{c % 10}"
        lats = [p[0] for p in pts]
        boundary = instability_boundary(pts)
        label = f"{SCENARIO_LABELS.get(key[0], key[0])} {key[1]}" + (
            f" ({key[2]})" if key[2] != "none" else ""
        )
        bounds.append(
            f"{label}: {'none within the sweep' if boundary is None else f'{boundary:g} ms'}"
        )
        for ax, (metric, ylabel, scale) in zip(axes, CURVES, strict=True):
            if metric == "success":
                ys = [st["success_rate"] for _, st in pts]
                es = [0.0] * len(pts)
            else:
                ys = [_metric(st, metric) * scale for _, st in pts]
                es = [(_metric(st, metric, "ci95") * scale) for _, st in pts]
                es = [0.0 if math.isnan(e) else e for e in es]
            ax.errorbar(lats, ys, yerr=es, color=color, marker="o", capsize=3, label=label)
            if boundary is not None:
                ax.axvline(boundary, color=color, linestyle=":", linewidth=1.2)
            ax.set_xlabel("one-way latency [ms]")
            ax.set_ylabel(ylabel)
        for lat, st in pts:
            rows.append([
                label, f"{lat:g}", str(st["trials"]), f"{st['success_rate'] * 100:.0f} %",
                _fmt(_m(st, "task_duration_s")), _fmt(_m(st, "tracking_error_rms_m"), 1e3, 1),
                _fmt(_m(st, "drift_m"), 1e3, 1), _fmt(_m(st, "rest_settle_s"), digits=1),
                _fmt(_m(st, "coupling_force_peak_n"), digits=1),
                _fmt(_metric(st, "stability_index"), digits=3),
                f"{_m(st, 'unstable') * 100:.0f} %", _fmt(_m(st, "channel_generated_j")),
                _fmt(_m(st, "latency_l2r_p50_ms")), _fmt(_m(st, "holds"), digits=1),
            ])  # fmt: skip
    axes[0].set_ylim(-0.05, 1.05)
    axes[0].legend(fontsize="small")
    fig.suptitle("latency curves (error bars: 95 % CI; dotted: instability boundary)")
    fig.tight_layout()
    fig.savefig(fig_dir / "latency.png", dpi=100)
    plt.close(fig)
    return [
        ("h", 2, "Latency curves"),
        ("img", "figures/latency.png", "latency curves"),
        ("p", "Instability boundary (lowest latency at which at least "
              f"{UNSTABLE_SHARE * 100:.0f} % of the trials are unstable by the stability "
              "rule: whether the arms come to rest once the operator stopped, else the "
              "oscillation index and envelope growth; or energy generated by the channel): "
              + "; ".join(bounds) + "."),
        ("table", ["line", "one-way [ms]", "trials", "success", "duration [s]",
                   "RMS error [mm]", "drift [mm]", "time to rest [s]", "peak force [N]",
                   "stability index",
                   "unstable",
                   "channel generated [J]", "measured l2r p50 [ms]", "holds"], rows),
    ]  # fmt: skip


def table1() -> list[Block]:
    """The paper's Table 1, measured now on the paper's five objects."""
    from telemap.mapping import DiffeomorphicMapping, LocallyLinearMapping
    from telemap.mapping.examples import paper_objects

    X, Y = paper_objects()
    t0 = time.perf_counter()
    ll = LocallyLinearMapping(X, Y)
    ll_learn = time.perf_counter() - t0
    dm = DiffeomorphicMapping(X, Y)

    def per_call(f: Any, n: int = 200) -> float:
        p = X.mean(axis=0)
        t = time.perf_counter()
        for _ in range(n):
            f(p, None)
        return (time.perf_counter() - t) / n

    ll_err = float(np.linalg.norm(ll.forward_batch(X) - Y, axis=1).mean())
    rows = [
        ["learning time", PAPER_TABLE1["learning"][0], PAPER_TABLE1["learning"][1],
         f"{ll_learn * 1e3:.2f} ms (construction)", f"{dm.learning_time_s * 1e3:.0f} ms"],
        ["forward Φ(X)", *PAPER_TABLE1["forward"],
         f"{per_call(ll.forward) * 1e6:.1f} µs", f"{per_call(dm.forward) * 1e6:.1f} µs"],
        ["backward Φ⁻¹(Y)", *PAPER_TABLE1["backward"],
         f"{per_call(ll.backward) * 1e6:.1f} µs", f"{per_call(dm.backward, 50) * 1e6:.1f} µs"],
        ["mean error dis(Φ(X) − Y)", *PAPER_TABLE1["error"],
         f"{ll_err * 1e3:.3f} mm", f"{dm.object_error_m * 1e3:.2f} mm"],
    ]  # fmt: skip
    return [
        ("h", 2, "The paper's Table 1, measured now"),
        ("p", "The paper's five objects; one evaluation at their centroid, averaged "
              "(`python -m benchmarks.bench_mapping` has the full benchmark)."),
        ("table", ["", "paper: locally linear", "paper: diffeomorphism",
                   "ours: locally linear", "ours: diffeomorphic"], rows),
    ]  # fmt: skip


def figure3(fig_dir: Path) -> list[Block]:
    """Figure 3 as a planar slice at the objects' mean height, beside the 3-D view."""
    from telemap.cli import plot_mapping
    from telemap.mapping import DiffeomorphicMapping, LocallyLinearMapping
    from telemap.mapping.examples import paper_objects
    from telemap.mapping.grid import map_lines

    X, Y = paper_objects()
    z = float(X[:, 2].mean())
    lo, hi = X.min(axis=0) - 0.05, X.max(axis=0) + 0.05
    s = np.linspace(0.0, 1.0, 60)
    lines = []
    for x in np.arange(lo[0], hi[0] + 1e-9, 0.04):
        lines.append(
            np.column_stack([np.full_like(s, x), lo[1] + s * (hi[1] - lo[1]), np.full_like(s, z)])
        )
    for y in np.arange(lo[1], hi[1] + 1e-9, 0.04):
        lines.append(
            np.column_stack([lo[0] + s * (hi[0] - lo[0]), np.full_like(s, y), np.full_like(s, z)])
        )
    grid = np.array(lines)
    panels = [
        (f"local workspace (slice z = {z:.3f} m)", grid, X),
        ("locally linear Φ", map_lines(LocallyLinearMapping(X, Y), grid), Y),
        ("diffeomorphic", map_lines(DiffeomorphicMapping(X, Y), grid), Y),
    ]
    plt = _plt()
    fig, axes = plt.subplots(1, 3, figsize=(14, 4.8))
    for ax, (title, g, objs) in zip(axes, panels, strict=True):
        for line in g:
            ax.plot(line[:, 0], line[:, 1], color="0.55", linewidth=0.6)
        ax.scatter(objs[:, 0], objs[:, 1], c=[f"C{i}" for i in range(len(objs))], s=40, zorder=3)
        ax.set_title(title)
        ax.set_xlabel("x [m]")
        ax.set_ylabel("y [m]")
        ax.set_aspect("equal")
    fig.suptitle("Figure 3, planar slice at the objects' mean height (x-y of the images)")
    fig.tight_layout()
    fig.savefig(fig_dir / "figure3_slice.png", dpi=100)
    plt.close(fig)
    import argparse

    parser = argparse.ArgumentParser()
    plot_mapping.add_arguments(parser)
    plot_mapping.run(parser.parse_args(["--out", str(fig_dir / "figure3_3d.png"), "--no-rrd"]))
    return [
        ("h", 2, "The paper's Figure 3"),
        ("p", "A grid in the local workspace and its images under the two mappings (the "
              "paper's five objects): the planar slice at the objects' mean height, then "
              "the 3-D view (`telemap plot-mapping`)."),
        ("img", "figures/figure3_slice.png", "Figure 3, planar slice"),
        ("img", "figures/figure3_3d.png", "Figure 3, 3-D"),
    ]  # fmt: skip


def write_report(out_dir: Path, sweep: Any, rows: list[dict[str, Any]]) -> Path:
    """Draw the figures and write ``report.md`` and ``report.html``; the Markdown path."""
    out_dir = Path(out_dir)
    fig_dir = out_dir / "figures"
    fig_dir.mkdir(parents=True, exist_ok=True)
    cells = cell_stats(rows)
    wall = [r["wall_time_s"] for r in rows if math.isfinite(r.get("wall_time_s", math.nan))]
    rtf = [
        r["real_time_factor"] for r in rows if math.isfinite(r.get("real_time_factor", math.nan))
    ]
    blocks: list[Block] = [
        ("h", 1, f"telemap experiment: {sweep.name}"),
        ("p", f"{len(cells)} cells, {len(rows)} of {len(sweep.trials)} trials finished; "
              f"clock {sweep.clock}, base seed "
              f"{sweep.base_seed}. Trial wall time {sum(wall):.0f} s in total "
              f"(mean {np.mean(wall) if wall else math.nan:.1f} s), mean real-time factor "
              f"{np.mean(rtf) if rtf else math.nan:.2f} (sim time / trial wall time, start-up "
              "included). Statistics per cell: `summary.json`; rows: `trials.parquet`."),
    ]  # fmt: skip
    f7, _ = fig7(cells, fig_dir)
    blocks += f7
    blocks += latency_curves(cells, fig_dir)
    blocks += table1()
    blocks += figure3(fig_dir)
    md = out_dir / "report.md"
    md.write_text(to_markdown(blocks))
    (out_dir / "report.html").write_text(to_html(blocks, sweep.name))
    return md


def to_markdown(blocks: list[Block]) -> str:
    """The blocks as Markdown."""
    out: list[str] = []
    for b in blocks:
        if b[0] == "h":
            out.append("#" * b[1] + " " + b[2])
        elif b[0] == "p":
            out.append(b[1])
        elif b[0] == "img":
            out.append(f"![{b[2]}]({b[1]})")
        elif b[0] == "table":
            head, rows = b[1], b[2]
            out.append("\n".join(
                ["| " + " | ".join(head) + " |", "|" + " --- |" * len(head)]
                + ["| " + " | ".join(r) + " |" for r in rows]
            ))  # fmt: skip
    return "\n\n".join(out) + "\n"


def to_html(blocks: list[Block], title: str) -> str:
    """The blocks as a standalone HTML page."""
    e = html.escape
    body: list[str] = []
    for b in blocks:
        if b[0] == "h":
            body.append(f"<h{b[1]}>{e(b[2])}</h{b[1]}>")
        elif b[0] == "p":
            body.append(f"<p>{e(b[1])}</p>")
        elif b[0] == "img":
            body.append(f'<p><img src="{e(b[1])}" alt="{e(b[2])}" style="max-width:100%"></p>')
        elif b[0] == "table":
            head = "".join(f"<th>{e(h)}</th>" for h in b[1])
            rows = "".join("<tr>" + "".join(f"<td>{e(c)}</td>" for c in r) + "</tr>" for r in b[2])
            body.append(f"<table><thead><tr>{head}</tr></thead><tbody>{rows}</tbody></table>")
    style = (
        "body{font-family:sans-serif;max-width:1200px;margin:2em auto}"
        "table{border-collapse:collapse}td,th{border:1px solid #bbb;padding:2px 6px}"
    )
    return (
        f"<!doctype html>\n<html><head><meta charset='utf-8'><title>{e(title)}</title>"
        f"<style>{style}</style></head><body>\n" + "\n".join(body) + "\n</body></html>\n"
    )
