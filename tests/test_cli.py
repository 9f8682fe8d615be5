"""The command line: subcommands are listed, unknown ones refused, values parsed strictly."""

from pathlib import Path

import pytest

from telemap import ConfigError, TelemapError
from telemap.cli import COMMANDS, main
from telemap.units import parse_duration_s, parse_fraction, parse_length_m


def test_help_lists_every_subcommand(capsys: pytest.CaptureFixture[str]) -> None:
    with pytest.raises(SystemExit) as exc:
        main(["--help"])
    assert exc.value.code == 0
    out = capsys.readouterr().out
    for name in COMMANDS:
        assert name in out


def test_unknown_subcommand_is_refused(capsys: pytest.CaptureFixture[str]) -> None:
    with pytest.raises(SystemExit) as exc:
        main(["no-such-command"])
    assert exc.value.code == 2
    assert "invalid choice" in capsys.readouterr().err


@pytest.mark.parametrize(
    ("text", "seconds"),
    [
        ("20ms", 0.02),
        ("0.02s", 0.02),
        ("500us", 5e-4),
        ("1.5", 1.5),
        (" 2 min ", 120.0),
        (0.1, 0.1),
    ],
)
def test_durations_parse_to_seconds(text: str, seconds: float) -> None:
    assert parse_duration_s(text) == pytest.approx(seconds)


@pytest.mark.parametrize("text", ["", "fast", "-5ms", "20 parsecs", "nan", "1e400"])
def test_bad_durations_name_the_value(text: str) -> None:
    with pytest.raises(ConfigError, match="latency"):
        parse_duration_s(text, name="latency")


def test_fractions_accept_percent_and_reject_out_of_range() -> None:
    assert parse_fraction("10%") == pytest.approx(0.1)
    assert parse_fraction("0.25") == pytest.approx(0.25)
    for bad in ("110%", "-0.1", "lots"):
        with pytest.raises(ConfigError, match="loss"):
            parse_fraction(bad, name="loss")


@pytest.mark.parametrize(
    ("text", "metres"), [("5cm", 0.05), ("50mm", 0.05), ("0.05", 0.05), (" 1m ", 1.0)]
)
def test_lengths_parse_to_metres(text: str, metres: float) -> None:
    assert parse_length_m(text) == pytest.approx(metres)


@pytest.mark.parametrize("text", ["", "wide", "5 parsecs", "infcm"])
def test_bad_lengths_name_the_value(text: str) -> None:
    with pytest.raises(ConfigError, match="--threshold"):
        parse_length_m(text, name="--threshold")


def test_config_error_is_a_telemap_error() -> None:
    assert issubclass(ConfigError, TelemapError)


def test_the_demo_summary_names_the_recordings_only_where_there_are_some(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    from telemap.cli.demo_summary import print_summary

    summary = {
        "scenario": "pick-and-place", "mapping": "locally-linear",
        "task": {"completed": True, "progress": 1.0, "duration_s": 9.0},
        "tracking_error_rms_m": 0.02, "tracking_error_max_m": 0.05,
        "latency_ms": {}, "round_trip_ms": {}, "dropped": {}, "holds": {},
        "injected_latency_ms": {"local_to_remote": 20.0, "remote_to_local": 20.0},
        "exit_codes": {"local": 0, "remote": 0}, "router": None, "security": None,
    }  # fmt: skip
    run = tmp_path / "run"
    print_summary(summary, run, None)
    out = capsys.readouterr().out
    assert "no recording" in out
    assert ".rrd" not in out
    assert "telemap view" not in out
    print_summary(summary, run, run)
    assert f"*.rrd: telemap view {run}" in capsys.readouterr().out
    elsewhere = tmp_path / "rec"
    print_summary(summary, run, elsewhere)
    out = capsys.readouterr().out
    assert f"telemap view {elsewhere}" in out
    assert f"telemap view {run}" not in out
