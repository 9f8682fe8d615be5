"""``telemap plot-mapping``: the paper's Figure 3, the local grid and its images.

Draws straight grid lines filling the local objects' box, and their images in the remote
workspace under the locally linear mapping (each point uses its nearest object as centre)
and under the diffeomorphic mapping, side by side, to a PNG (matplotlib, Agg backend); the
same lines and both object sets go to a Rerun recording (``.rrd``) with one 3D view per
panel. Objects: the paper-like five-object set (default), a seeded random configuration
(``--seed``), or your own (``--points``).

Example::

    telemap plot-mapping --out figure3.png --rrd figure3.rrd --grid 0.08
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path
from typing import Any

import numpy as np

from telemap.errors import ConfigError

_PANELS = (
    ("local", "local workspace"),
    ("locally_linear", "remote: locally linear Φ(grid)"),
    ("diffeomorphic", "remote: diffeomorphic Φ(grid)"),
)


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Options of ``telemap plot-mapping``."""
    parser.add_argument(
        "--out", type=Path, default=Path("figure3.png"), help="PNG to write (default: %(default)s)"
    )
    parser.add_argument(
        "--rrd",
        type=Path,
        default=None,
        help="Rerun recording to write (default: the PNG path with suffix .rrd)",
    )
    parser.add_argument("--no-rrd", action="store_true", help="write the PNG only")
    parser.add_argument(
        "--grid", type=float, default=0.08, help="grid spacing [m] (default: %(default)s)"
    )
    parser.add_argument(
        "--margin", type=float, default=0.05, help="grid margin around the objects [m]"
    )
    group = parser.add_mutually_exclusive_group()
    group.add_argument(
        "--seed", type=int, default=None, help="use a seeded random valid configuration"
    )
    group.add_argument(
        "--points",
        default=None,
        help='objects as JSON (inline or a file): {"local": [[x,y,z],...], "remote": [...]} [m]',
    )
    parser.add_argument(
        "--objects", type=int, default=5, help="number of objects with --seed (default: 5)"
    )


def _objects(args: argparse.Namespace) -> tuple[np.ndarray, np.ndarray]:
    from telemap.mapping import LocallyLinearMapping, MappingError
    from telemap.mapping.examples import paper_objects, random_objects

    if args.points is not None:
        text = str(args.points)
        path = Path(text)
        try:
            if not text.lstrip().startswith("{") and path.is_file():
                text = path.read_text()
            data = json.loads(text)
            X = np.array(data["local"], dtype=float)
            Y = np.array(data["remote"], dtype=float)
        except (OSError, ValueError, KeyError, TypeError) as exc:
            raise ConfigError(
                f"--points: cannot read objects from {args.points!r} ({exc}); expected JSON "
                '{"local": [[x,y,z], ...], "remote": [[x,y,z], ...]}'
            ) from None
        return X, Y
    if args.seed is not None:
        rng = np.random.default_rng(args.seed)
        for _ in range(10_000):
            X, Y = random_objects(args.objects, rng, 0.03)
            Y = Y + np.array([0.05, -0.05, 0.0])
            try:
                LocallyLinearMapping(X, Y)
            except MappingError:
                continue
            return X, Y
        raise ConfigError(f"--seed {args.seed}: no valid configuration of {args.objects} objects")
    return paper_objects()


def _check(args: argparse.Namespace) -> tuple[np.ndarray, np.ndarray]:
    """Validate every option before anything is drawn or written; the objects X, Y [m]."""
    from telemap.core.options import check_writable, make_dir
    from telemap.mapping import LocallyLinearMapping, MappingError

    if not (np.isfinite(args.grid) and 1e-3 <= args.grid <= 1.0):
        raise ConfigError(f"--grid {args.grid}: must be a spacing in [0.001, 1] m")
    if not (np.isfinite(args.margin) and 0.0 <= args.margin <= 1.0):
        raise ConfigError(f"--margin {args.margin}: must be in [0, 1] m")
    if not 4 <= args.objects <= 100:
        raise ConfigError(f"--objects {args.objects}: must be in 4..100")
    X, Y = _objects(args)
    if args.points is not None:
        try:
            LocallyLinearMapping(X, Y)
        except MappingError as exc:
            raise ConfigError(f"--points {args.points!r}: {exc}") from None
    for option, path in (("--out", args.out), ("--rrd", args.rrd)):
        if path is not None:
            if path.is_dir():
                raise ConfigError(f"{option} {str(path)!r}: is a directory, expected a file")
            make_dir(path.parent, option, path)
            check_writable(path, option)
    return X, Y


def run(args: argparse.Namespace) -> int:
    """Build both mappings, draw the PNG, write the recording."""
    X, Y = _check(args)  # before matplotlib: its first import may build a font cache
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from telemap.mapping import DiffeomorphicMapping, LocallyLinearMapping
    from telemap.mapping.grid import grid_lines, map_lines

    ll = LocallyLinearMapping(X, Y)
    dm = DiffeomorphicMapping(X, Y)
    lines = grid_lines(X.min(0) - args.margin, X.max(0) + args.margin, args.grid)
    panels = {
        "local": (lines, X),
        "locally_linear": (map_lines(ll, lines), Y),
        "diffeomorphic": (map_lines(dm, lines), Y),
    }

    fig = plt.figure(figsize=(15, 5.2))
    for k, (key, title) in enumerate(_PANELS):
        ax: Any = fig.add_subplot(1, 3, k + 1, projection="3d")
        grid, objects = panels[key]
        for line in grid:
            ax.plot(line[:, 0], line[:, 1], line[:, 2], color="0.55", linewidth=0.4)
        ax.scatter(*objects.T, c=[f"C{i}" for i in range(len(objects))], s=40, depthshade=False)
        ax.set_title(title)
        ax.set_xlabel("x [m]")
        ax.set_ylabel("y [m]")
        ax.set_zlabel("z [m]")
        ax.view_init(elev=28, azim=-60)
    fig.suptitle(
        f"Figure 3: grid ({args.grid:g} m) and its images; diffeomorphic: "
        f"{dm.n_kernels} kernels, learnt in {dm.learning_time_s * 1e3:.0f} ms, "
        f"mean object error {dm.object_error_m * 1e3:.2f} mm"
    )
    fig.tight_layout()
    fig.savefig(args.out, dpi=110)
    plt.close(fig)
    print(f"wrote {args.out}")

    if not args.no_rrd:
        rrd = args.rrd if args.rrd is not None else args.out.with_suffix(".rrd")
        _write_rrd(rrd, panels)
        print(f"wrote {rrd}")
    return 0


def _write_rrd(path: Path, panels: dict[str, tuple[np.ndarray, np.ndarray]]) -> None:
    import rerun as rr
    import rerun.blueprint as rrb

    blueprint = rrb.Horizontal(
        *(rrb.Spatial3DView(origin=f"/{key}", name=title) for key, title in _PANELS)
    )
    rec = rr.RecordingStream("telemap_plot_mapping")
    path.parent.mkdir(parents=True, exist_ok=True)
    rec.save(path, default_blueprint=blueprint)
    for key, (grid, objects) in panels.items():
        rec.log(
            f"{key}/grid", rr.LineStrips3D(grid, radii=0.0015, colors=(140, 140, 140)), static=True
        )
        rec.log(
            f"{key}/objects",
            rr.Points3D(
                objects,
                radii=0.012,
                labels=[str(i) for i in range(len(objects))],
                class_ids=np.arange(len(objects)),
            ),
            static=True,
        )
    rec.flush()
