"""``telemap plot-mapping`` writes a real PNG and a Rerun recording, and refuses bad input."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from telemap.cli import main

PNG_MAGIC = b"\x89PNG\r\n\x1a\n"


def test_writes_the_figure_and_the_recording(tmp_path: Path) -> None:
    png, rrd = tmp_path / "fig" / "figure3.png", tmp_path / "figure3.rrd"
    assert main(["plot-mapping", "--out", str(png), "--rrd", str(rrd), "--grid", "0.1"]) == 0
    data = png.read_bytes()
    assert data.startswith(PNG_MAGIC)
    assert len(data) > 50_000  # three panels of lines, not an empty canvas
    raw = rrd.read_bytes()
    assert len(raw) > 20_000
    assert raw[:4] == b"RRF2"  # Rerun's file header


def test_the_recording_holds_all_panels_and_a_blueprint(tmp_path: Path) -> None:
    from rerun.chunk import RrdReader

    rrd = tmp_path / "f.rrd"
    assert main(["plot-mapping", "--out", str(tmp_path / "f.png"), "--rrd", str(rrd)]) == 0
    reader = RrdReader(rrd)
    paths = set(reader.store().schema().entity_paths())
    for key in ("local", "locally_linear", "diffeomorphic"):
        assert f"/{key}/grid" in paths
        assert f"/{key}/objects" in paths
    assert len(reader.blueprints()) == 1  # three side-by-side 3D views


def test_custom_points_and_seed(tmp_path: Path) -> None:
    points = {
        "local": [[0, 0, 0], [0.3, 0, 0.05], [0, 0.3, 0.1], [0.1, 0.1, 0.3], [0.3, 0.3, 0.2]],
        "remote": [[0, 0, 0], [0.32, 0, 0.05], [0, 0.28, 0.1], [0.1, 0.12, 0.3], [0.3, 0.3, 0.25]],
    }
    png = tmp_path / "p.png"
    args = ["plot-mapping", "--out", str(png), "--no-rrd", "--grid", "0.1"]
    assert main([*args, "--points", json.dumps(points)]) == 0
    assert png.read_bytes().startswith(PNG_MAGIC)
    assert not png.with_suffix(".rrd").exists()
    assert main([*args, "--seed", "3", "--objects", "6"]) == 0


@pytest.mark.parametrize(
    ("extra", "message"),
    [
        (["--grid", "0"], "--grid"),
        (["--points", "{not json"], "--points"),
        (["--points", '{"local": [[0,0,0]], "remote": [[0,0,0]]}'], "at least 4 objects"),
        (["--seed", "1", "--objects", "3"], "--objects"),
    ],
)
def test_bad_input_is_a_one_line_error(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], extra: list[str], message: str
) -> None:
    code = main(["plot-mapping", "--out", str(tmp_path / "x.png"), "--no-rrd", *extra])
    assert code == 2
    assert message in capsys.readouterr().err


def test_an_output_that_cannot_be_written_is_refused_before_anything_is_drawn(
    capsys: pytest.CaptureFixture[str],
) -> None:
    """/proc takes no new file, even from root (who passes every permission check)."""
    assert main(["plot-mapping", "--out", "/proc/telemap-x.png", "--no-rrd"]) == 2
    err = capsys.readouterr().err.strip()
    assert err.splitlines() == [
        "telemap plot-mapping: error: --out '/proc/telemap-x.png': cannot write it "
        "(No such file or directory)"
    ]


def test_a_writable_output_is_not_left_behind_by_the_check(tmp_path: Path) -> None:
    from telemap.core.options import check_writable

    check_writable(tmp_path / "new.png", "--out")
    assert not (tmp_path / "new.png").exists()
    (tmp_path / "old.png").write_bytes(b"kept")
    check_writable(tmp_path / "old.png", "--out")
    assert (tmp_path / "old.png").read_bytes() == b"kept"
