"""Delay stability in lockstep (deterministic): the free-space case at 200 ms one way.

The operator reaches over a cup and lets go of the handle (``robot/scenes/free-space.toml``),
so after that only the coupling acts on the arms: what they do is the channel's. With the
plain coupling the oscillation grows and the channel generates energy; with ``--passivity
tdpa`` the arms ring down and the channel stays passive. Asserted on the documented metric
(:func:`telemap.core.summary.site_unstable`, the ``stability`` object of ``summary.json``).
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import pytest
from site_procs import run_demo

from telemap.core.summary import (
    CHANNEL_ENERGY_MAX_J,
    REST_GROWTH_FLOOR_M_S,
    REST_SETTLED_M_S,
    STABILITY_DECAY_MAX,
    STABILITY_GROWTH_MAX,
    STABILITY_INDEX_MAX,
    site_unstable,
    stability_object,
)

ARGS = (
    "--clock", "lockstep", "--scenario", "free-space", "--latency", "200ms",
    "--duration", "9s", "--no-record", "--seed", "0",
)  # fmt: skip


def test_the_threshold_counts_an_oscillation_that_dies_out_as_stable() -> None:
    assert site_unstable(STABILITY_INDEX_MAX * 1.5, 1.0)
    assert not site_unstable(STABILITY_INDEX_MAX * 1.5, STABILITY_DECAY_MAX * 0.9)
    assert site_unstable(STABILITY_INDEX_MAX * 1.5, math.nan)
    assert site_unstable(STABILITY_INDEX_MAX * 0.6, STABILITY_GROWTH_MAX * 1.1)
    assert not site_unstable(STABILITY_INDEX_MAX * 0.6, 1.0)
    assert not site_unstable(math.nan, math.nan)


def test_the_channel_energy_counts_the_layers_dampers_as_part_of_the_network() -> None:
    def site(work_j: float, controller: str | None, dissipated_j: float) -> dict[str, object]:
        p: dict[str, object] = {"in_j": 1.0, "out_j": 1.0, "dissipated_j": dissipated_j}
        if controller is not None:
            p["controller"] = controller
        stab = {"index": 0.01, "envelope_growth": 1.0}
        return {"motion": {"coupling_work_j": work_j, "stability": stab}, "passivity": p}

    # the coupling wrenches gave the arms 3 J, the dampers beside them took 4 J: passive
    st = stability_object(site(2.0, "impedance", 3.0), site(1.0, "impedance", 1.0), "tdpa")
    assert st["channel_generated_j"] == pytest.approx(-1.0)
    assert not st["unstable"]
    # a drift controller acts through the coupling wrench itself: its share is in the work
    st = stability_object(
        site(2.0, "impedance", 0.0), site(1.0, "admittance with drift compensation", 5.0), "tdpa"
    )
    assert st["channel_generated_j"] == pytest.approx(3.0)
    assert st["unstable"]
    # the rotational dampers act beside the coupling torque: their share counts too
    a, b = site(2.0, "impedance", 1.0), site(1.0, "impedance", 1.0)
    for s_ in (a, b):
        s_["passivity"]["rotation"] = {  # type: ignore[index]
            "in_j": 0.1, "out_j": 0.2, "dissipated_j": 0.25, "controller": "impedance",
        }  # fmt: skip
    st = stability_object(a, b, "tdpa")
    assert st["channel_generated_j"] == pytest.approx(0.5)
    assert st["energy"]["local"]["rotation"]["dissipated_j"] == 0.25
    st = stability_object(site(0.2, None, 0.0), site(0.2, None, 0.0), "none")
    assert st["channel_generated_j"] == pytest.approx(0.4)
    assert not st["unstable"]


@pytest.mark.slow
def test_at_200_ms_the_plain_coupling_oscillates_and_the_tdpa_layer_keeps_it_stable(
    tmp_path: Path,
) -> None:
    plain, _ = run_demo(tmp_path, "plain", *ARGS, "--passivity", "none")
    tdpa, _ = run_demo(tmp_path, "tdpa", *ARGS, "--passivity", "tdpa")
    for s in (plain, tdpa):  # the hand did let go, so the coupling alone moved the arms
        assert s["sites"]["local"]["operator"]["phase"] == "let-go"
    st = plain["stability"]
    assert st["unstable"]
    for site in ("local", "remote"):
        assert st["oscillation_index"][site] > STABILITY_INDEX_MAX
        assert st["envelope_growth"][site] > STABILITY_GROWTH_MAX  # it grows
    assert st["channel_generated_j"] > CHANNEL_ENERGY_MAX_J
    st = tdpa["stability"]
    assert not st["unstable"], st
    for site in ("local", "remote"):
        assert not site_unstable(st["oscillation_index"][site], st["envelope_growth"][site])
        assert st["envelope_growth"][site] < STABILITY_DECAY_MAX  # it rings down
    assert st["channel_generated_j"] < 0.0  # passive
    assert st["energy"]["remote"]["dissipated_j"] > 0.0  # the remote's controller acted
    # the layer's remote shifts its target (position-drift compensation), the local damps
    remote, local = tdpa["sites"]["remote"]["passivity"], tdpa["sites"]["local"]["passivity"]
    assert remote["controller"] == "admittance with drift compensation"
    assert local["controller"] == "impedance"
    drift = remote["drift"]
    assert 0.0 < drift["max_m"] <= drift["cap_m"]
    assert drift["final_m"] < 0.1 * drift["max_m"]  # brought back once the arms rest
    for s in (plain, tdpa):  # the hand let go early enough: the rest window decides
        assert s["stability"]["verdict"] == "rest"
    assert plain["stability"]["rest"]["local"]["last_m_s"] > REST_SETTLED_M_S
    assert tdpa["stability"]["rest"]["remote"]["last_m_s"] < REST_GROWTH_FLOOR_M_S

    # the rotational port: the plain coupling's orientation channel generates too (the
    # ports' output beyond their input), the layer's rotational dampers keep it passive
    def rotational_net_j(s: dict[str, Any]) -> float:
        rot = [s["stability"]["energy"][site]["rotation"] for site in ("local", "remote")]
        return sum(r["out_j"] - r["in_j"] - r["dissipated_j"] for r in rot)

    assert rotational_net_j(plain) > CHANNEL_ENERGY_MAX_J
    assert rotational_net_j(tdpa) < 0.0
    for site in ("local", "remote"):
        rot = tdpa["stability"]["energy"][site]["rotation"]
        assert rot["dissipated_j"] > 0.0  # both sites' rotational dampers acted
        assert 0.0 < rot["max_damping_n_m_s_per_rad"] <= rot["damping_cap_n_m_s_per_rad"]
        assert plain["stability"]["energy"][site]["rotation"]["dissipated_j"] == 0.0
        assert tdpa["sites"][site]["passivity"]["rotation"]["refused_decreasing"] == 0


@pytest.mark.slow
def test_pick_and_place_at_200_ms_comes_to_rest_with_the_layer_and_keeps_ringing_without(
    tmp_path: Path,
) -> None:
    """While the operator moves, both couplings ripple at 200 ms one way (the whole-run index
    is above its threshold for both); once its plan is done and the hand holds still, the
    plain coupling keeps oscillating and the layered one comes to rest."""
    args = (
        "--clock", "lockstep", "--scenario", "pick-and-place", "--latency", "200ms",
        "--duration", "20s", "--no-record", "--seed", "1",
    )  # fmt: skip
    plain, _ = run_demo(tmp_path, "pp-plain", *args, "--passivity", "none")
    tdpa, _ = run_demo(tmp_path, "pp-tdpa", *args, "--passivity", "tdpa")
    for s in (plain, tdpa):
        assert s["sites"]["local"]["operator"]["done"]
        assert s["stability"]["verdict"] == "rest"
        assert max(s["stability"]["oscillation_index"].values()) > STABILITY_INDEX_MAX
    assert plain["stability"]["unstable"]
    for site in ("local", "remote"):
        assert plain["stability"]["rest"][site]["last_m_s"] > REST_SETTLED_M_S
        assert tdpa["stability"]["rest"][site]["last_m_s"] < REST_GROWTH_FLOOR_M_S
    assert not tdpa["stability"]["unstable"], tdpa["stability"]


@pytest.mark.slow
def test_at_1_s_one_way_the_layers_cap_follows_the_round_trip_and_the_arms_come_to_rest(
    tmp_path: Path,
) -> None:
    """Free space at 1 s one way: with a fixed 200 N s/m cap the controllers sat at it and
    the arms still rang 16 s later; the cap grown with the 2 s round trip keeps the channel
    passive and brings them to rest within the 8-round-trip window."""
    from telemap.core.passivity import DAMPING_MAX_N_S_PER_M, damping_cap, reserve
    from telemap.core.summary import rest_run_s

    args = (
        "--clock", "lockstep", "--scenario", "free-space", "--latency", "1000ms",
        "--duration", "26s", "--no-record", "--seed", "0", "--passivity", "tdpa",
    )  # fmt: skip
    s, _ = run_demo(tmp_path, "tdpa-1s", *args)
    local = s["sites"]["local"]
    assert local["operator"]["done_at_s"] + rest_run_s(2.0) < 26.0  # a window that decides
    for site in ("local", "remote"):
        p = s["sites"][site]["passivity"]
        assert p["damping_cap_n_s_per_m"] == pytest.approx(damping_cap(2.0), rel=0.01)
        assert p["damping_cap_n_s_per_m"] > 4 * DAMPING_MAX_N_S_PER_M
        assert p["max_damping_n_s_per_m"] > DAMPING_MAX_N_S_PER_M  # it used the room
        assert p["reserve_min_j"] == pytest.approx(reserve(2.0), rel=0.05)  # and the reserve
    st = s["stability"]
    assert st["verdict"] == "rest"
    assert not st["unstable"], st
    assert st["channel_generated_j"] < 0.0
    for site in ("local", "remote"):
        assert st["rest"][site]["settled_s"] is not None  # at rest before the window's end


def test_the_free_space_operator_pulls_toward_the_goal_then_lets_go() -> None:
    import numpy as np

    from telemap.robot.operator_free import FreeSpaceOperator
    from telemap.robot.scene import load_scenario
    from telemap.robot.types import CartesianState

    scenario = load_scenario("free-space")
    op = FreeSpaceOperator(scenario, seed=0, start_s=0.0)
    start = np.array([0.30, 0.0, 0.48])
    ee = CartesianState.from_model(start, np.eye(3), np.zeros(6), 0.0)
    op.step(0.0, ee)
    pulls = [op.step(t, ee) for t in np.arange(0.0, 1.5, 0.01)]
    toward = scenario.local.object(scenario.task.goal).position_m - start
    assert max(float(np.dot(a.wrench[:3], toward)) for a in pulls) > 0.0  # toward the cup
    assert all(a.phase == "reach" for a in pulls)
    after = [op.step(t, ee) for t in np.arange(1.5, 5.0, 0.01)]
    assert after[-1].phase == "let-go"
    assert after[-1].done
    assert op.release_s is not None
    # from the moment it let go, the hand puts nothing on the handle
    assert all(not a.wrench.any() for a in after if a.phase == "let-go")
    assert not any(a.gripper_closed or a.clutch_request for a in pulls + after)


def test_the_free_space_case_runs_with_every_mapping(tmp_path: Path) -> None:
    """The local site feeds the delayed remote view to the operator with the direct
    mapping: the free-space operator must take it too (it crashed the loop once)."""
    for mapping in ("direct", "diffeomorphic"):
        summary, out = run_demo(
            tmp_path, mapping, "--scenario", "free-space", "--mapping", mapping,
            "--clock", "lockstep", "--duration", "1.5s", "--no-record",
        )  # fmt: skip
        assert summary["exit_codes"] == {"local": 0, "remote": 0, "router": 0}, out


@pytest.mark.slow
def test_tdpa_damper_runs_a_damper_at_the_remote_too_and_keeps_the_channel_passive(
    tmp_path: Path,
) -> None:
    """``--passivity tdpa-damper``: the layer of earlier releases, a damper at the remote
    instead of its drift; the channel stays passive and the arms come to rest."""
    s, _ = run_demo(tmp_path, "damper", *ARGS, "--passivity", "tdpa-damper")
    st = s["stability"]
    assert st["passivity"] == "tdpa-damper"
    remote, local = s["sites"]["remote"]["passivity"], s["sites"]["local"]["passivity"]
    assert remote["mode"] == local["mode"] == "tdpa-damper"
    assert remote["controller"] == local["controller"] == "impedance"
    assert "drift" not in remote
    assert st["energy"]["remote"]["dissipated_j"] > 0.0  # it acted
    assert st["channel_generated_j"] < 0.0  # passive
    assert st["verdict"] == "rest"
    assert not st["unstable"], st


@pytest.mark.slow
def test_the_recording_shows_each_port_s_energies_damping_and_drift(tmp_path: Path) -> None:
    """``plots/energy_in_j``, ``energy_out_j``, ``energy_dissipated_j``, ``damping_n_s_per_m``
    and ``drift_m`` per site: the observers' cumulative energies (never decreasing; so is
    the local damper's dissipation), ending where the summary does; the damping and the
    drift within their caps."""
    import numpy as np

    from telemap.core.recording import read_scalars

    args = [a for a in ARGS if a != "--no-record"]
    s, _ = run_demo(tmp_path, "rec", *args, "--passivity", "tdpa")
    run = tmp_path / "rec"
    for site in ("local", "remote"):
        p = s["sites"][site]["passivity"]
        series = {
            k: read_scalars(run / f"{site}.rrd", f"plots/{k}/{site}")[1]
            for k in ("energy_in_j", "energy_out_j", "energy_dissipated_j", "damping_n_s_per_m",
                      "drift_m")
        }  # fmt: skip
        for k in ("energy_in_j", "energy_out_j", "energy_dissipated_j"):
            v = series[k]
            assert len(v) > 100
            if k != "energy_dissipated_j" or site == "local":  # a damper only ever takes;
                assert np.all(np.diff(v) >= -1e-12), k  # the drift's return gives back
            assert v[-1] == pytest.approx(p[k.removeprefix("energy_")], rel=0.05, abs=1e-3), k
        damping = series["damping_n_s_per_m"]
        assert damping.min() >= 0.0
        assert damping.max() <= p["damping_cap_n_s_per_m"]
        assert damping.max() > 0.0  # the controller acted
        rot = p["rotation"]
        for k in ("in_j", "out_j", "dissipated_j"):
            v = read_scalars(run / f"{site}.rrd", f"plots/energy_rot_{k}/{site}")[1]
            assert np.all(np.diff(v) >= -1e-12), k  # cumulative, and a damper only takes
            assert v[-1] == pytest.approx(rot[k], rel=0.05, abs=1e-3), k
        beta = read_scalars(run / f"{site}.rrd", f"plots/damping_rot_n_m_s_per_rad/{site}")[1]
        assert beta.min() >= 0.0
        assert beta.max() <= rot["damping_cap_n_m_s_per_rad"]
        drift = series["drift_m"]
        if site == "remote":
            assert 0.0 < drift.max() <= p["drift"]["cap_m"] * math.sqrt(3) + 1e-9
        else:
            assert not drift.any()  # the local has a damper, no drift
