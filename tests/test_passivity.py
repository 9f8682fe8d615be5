"""Time Domain Passivity (telemap.core.passivity): observers, controllers, the energy stream."""

from __future__ import annotations

import itertools
import math
from typing import Any

import numpy as np
import pytest

from telemap.core.passivity import (
    DAMPING_CAP_CEILING_N_S_PER_M,
    DAMPING_CAP_ROUND_TRIP_S,
    DAMPING_MAX_N_S_PER_M,
    RESERVE_J,
    RESERVE_ROT_J,
    DriftPC,
    EnergyReference,
    ImpedancePC,
    PortObserver,
    damping_cap,
    reserve,
    rotational_reserve,
)

DT = 1e-3


def test_the_observer_integrates_the_analytic_energy_of_a_spring_per_axis() -> None:
    # x = A sin(w t) on each axis, f = -k x (a spring in the network): the network takes
    # energy while the arm moves away and gives it back on the way in, a quarter period
    # each: over one period E_in = E_out = 2 * (k A^2 / 2) per axis.
    k, w = 300.0, 2.0 * math.pi
    amp = np.array([0.01, 0.02, 0.03])
    obs = PortObserver(DT)
    n = round(2 * math.pi / w / DT)
    for j in range(n):
        t = (j + 0.5) * DT
        x = amp * math.sin(w * t)
        v = amp * w * math.cos(w * t)
        obs.add(-k * x, v)
    expected = k * amp**2
    assert obs.in_axes_j == pytest.approx(expected.tolist(), rel=2e-3)
    assert obs.out_axes_j == pytest.approx(expected.tolist(), rel=2e-3)
    assert obs.in_j == pytest.approx(float(expected.sum()), rel=2e-3)


def test_the_observer_of_a_damper_sees_only_input_energy() -> None:
    b = 10.0
    obs = PortObserver(DT)
    for j in range(1000):
        v = np.array([math.sin(j * DT * 3.0), 0.2, -0.1])
        obs.add(-b * v, v)
    assert obs.out_j == 0.0
    analytic = b * sum(math.sin(j * DT * 3.0) ** 2 + 0.05 for j in range(1000)) * DT
    assert obs.in_j == pytest.approx(analytic, rel=1e-9)


def test_the_impedance_controller_dissipates_exactly_the_deficit_and_never_adds_energy() -> None:
    rng = np.random.default_rng(3)
    pc = ImpedancePC(DT)
    out, peer = 0.0, 0.0
    for _ in range(5000):
        out += abs(rng.normal()) * 1e-3
        peer += abs(rng.normal()) * 0.8e-3
        v = rng.normal(size=3) * 0.1
        before = pc.dissipated_j
        f = pc.step(out, peer, v)
        power = -float(np.dot(f, v))
        assert power >= 0.0  # the damper only takes energy
        assert pc.dissipated_j - before == pytest.approx(power * DT, abs=1e-15)
        assert pc.damping <= DAMPING_MAX_N_S_PER_M
        # below the cap it leaves no deficit: out <= peer + dissipated
        if pc.damping < DAMPING_MAX_N_S_PER_M:
            assert out <= peer + pc.dissipated_j + 1e-12


def test_a_vanishing_velocity_is_floored_and_the_deficit_carries_over() -> None:
    pc = ImpedancePC(DT)
    f = pc.step(1.0, 0.0, np.zeros(3))
    assert f == [0.0, 0.0, 0.0]
    assert math.isfinite(pc.damping)
    assert pc.damping == DAMPING_MAX_N_S_PER_M
    f = pc.step(1.0, 0.0, np.array([1e-9, 0.0, 0.0]))
    assert all(math.isfinite(x) for x in f)
    assert pc.dissipated_j < 1.0  # still owed
    assert pc.step(math.nan, 0.0, np.ones(3)) == [0.0, 0.0, 0.0]


def test_a_surplus_above_the_reserve_is_forgotten_and_what_exceeds_it_is_dissipated() -> None:
    # The peer gave 10 J, nothing left yet: only RESERVE_J of it stays a budget. Then the
    # port gives out RESERVE_J + 0.01 J: the damper dissipates the 0.01 J in one tick.
    v = np.array([0.3, 0.0, 0.0])
    pc = ImpedancePC(DT)
    assert pc.step(0.0, 10.0, v) == [0.0, 0.0, 0.0]
    assert pc.forgotten_j == pytest.approx(10.0 - RESERVE_J)
    f = pc.step(RESERVE_J + 0.01, 10.0, v)
    assert f[0] < 0.0
    assert f[1] == f[2] == 0.0
    assert pc.dissipated_j == pytest.approx(0.01)
    # the unbounded reference keeps the whole 10 J and does not act
    unbounded = ImpedancePC(DT, reserve_j=math.inf)
    unbounded.step(0.0, 10.0, v)
    assert unbounded.step(RESERVE_J + 0.01, 10.0, v) == [0.0, 0.0, 0.0]
    # the drift controller likewise: a drift along v, none with the unbounded reference
    pc_r, pc_inf = DriftPC(DT, kp=300.0), DriftPC(DT, kp=300.0, reserve_j=math.inf)
    for p in (pc_r, pc_inf):
        p.step(0.0, 10.0, v)
        p.step(RESERVE_J + 0.01, 10.0, v)
    assert pc_r.drift_m[0] > 0.0
    assert pc_inf.drift_m == [0.0, 0.0, 0.0]


def test_with_a_lossless_delay_free_channel_the_controllers_never_act() -> None:
    # The energy that leaves one port is exactly what entered the other, the same tick.
    rng = np.random.default_rng(7)
    local, remote = PortObserver(DT), PortObserver(DT)
    pc_l, pc_r = ImpedancePC(DT), DriftPC(DT, kp=300.0)
    for _ in range(3000):
        f = rng.normal(size=3)
        v_l = rng.normal(size=3) * 0.1
        # a lossless rigid channel: the remote moves like the local, with the opposite force
        local.add(f, v_l)
        remote.add(pc_r.network_force(-f), v_l)
        assert pc_l.step(local.out_j, remote.in_j, v_l) == [0.0, 0.0, 0.0]
        assert pc_r.step(remote.out_j, local.in_j, v_l) == [0.0, 0.0, 0.0]
    assert pc_l.active_ticks == pc_r.active_ticks == 0
    assert pc_l.dissipated_j == pc_r.dissipated_j == 0.0


def test_the_drift_controller_keeps_the_port_passive_and_returns_its_drift() -> None:
    # A port that gives out energy with nothing coming in: the drift is set along the
    # velocity (the spring then absorbs), the port's balance stays >= 0 up to one tick.
    kp = 300.0
    pc = DriftPC(DT, kp=kp)
    out = 0.0
    v = np.array([0.1, 0.0, 0.0])
    for _ in range(200):
        out += 1e-4  # 0.1 W out of the network
        pc.step(out, 0.0, v)
        assert 0.0 - out + pc.dissipated_j >= -1.5e-4  # one tick's flow at most
    assert pc.drift_m[0] > 0.0
    assert pc.drift_m[1] == pc.drift_m[2] == 0.0
    # energy comes in: the drift returns, never faster than the cap, and the controller
    # gives back no more than it took
    peer = out + 1.0
    for _ in range(20000):
        prev = pc.drift_norm_m
        pc.step(out, peer, v)
        assert prev - pc.drift_norm_m <= pc.drift_return * DT + 1e-12
        assert pc.dissipated_j >= -1e-12
    assert pc.drift_norm_m < 1e-9


def test_the_energy_stream_refuses_a_decreasing_value_and_restarts_per_incarnation() -> None:
    ref = EnergyReference()
    assert ref.offer(0.0, 11) == "new"
    assert ref.offer(1.0, 11) == "ok"
    assert ref.offer(0.5, 11) == "decreasing"
    assert ref.peer_in_j == 1.0
    assert ref.refused == 1
    assert ref.offer(math.nan, 11) == "decreasing"
    assert ref.offer(1.0, 11) == "ok"  # equal is fine
    assert ref.offer(0.2, 12) == "new"  # a restarted peer: a new stream
    assert ref.received_j == 0.0
    assert ref.offer(0.7, 12) == "ok"
    assert ref.received_j == pytest.approx(0.5)


@pytest.mark.parametrize("field", ["passivity_energy_j", "passivity_energy_rot_j"])
def test_a_negative_or_non_finite_energy_field_is_refused_when_built_or_decoded(
    field: str,
) -> None:
    from telemap.protocol import EEState, ProtocolError

    for bad in (-1e-9, math.nan, math.inf):
        with pytest.raises(ProtocolError, match=field):
            EEState(
                site="local", seq=1, stamp_ns=1, position_m=(0.0, 0.0, 0.0),
                orientation_wxyz=(1.0, 0.0, 0.0, 0.0), **{field: bad},
            )  # fmt: skip


def test_a_site_refuses_a_decreasing_energy_like_a_bad_message_and_keeps_the_last_state() -> None:
    import threading
    from collections import Counter
    from types import SimpleNamespace

    from telemap.core.site_passivity import SitePassivity
    from telemap.core.tick import SiteCore
    from telemap.protocol import EEState

    site: Any = object.__new__(SiteCore)
    site.passivity = SitePassivity(
        SimpleNamespace(dt_s=DT, passivity="tdpa", site="local"),  # type: ignore[arg-type]
        SimpleNamespace(),  # type: ignore[arg-type]  (the local's damper needs no gains)
    )
    site._incoming = SimpleNamespace(dropped=Counter())
    site.link = SimpleNamespace(stats=SimpleNamespace(lock=threading.Lock()))
    site.peer = "remote"
    events: list[str] = []
    site.event = lambda text, level="INFO": events.append(text)

    def state(energy: float) -> EEState:
        return EEState(
            site="remote", seq=1, stamp_ns=1, position_m=(0.0, 0.0, 0.0),
            orientation_wxyz=(1.0, 0.0, 0.0, 0.0), passivity_energy_j=energy, incarnation=5,
        )  # fmt: skip

    assert site._energy_ok(state(0.0))
    assert site._energy_ok(state(2.0))
    assert not site._energy_ok(state(1.0))
    assert site._incoming.dropped["energy_decreasing"] == 1
    assert site.passivity.energy_ref.received_j == 2.0
    assert any("passivity energy" in e for e in events)


def test_the_damping_cap_grows_with_the_round_trip_beyond_200_ms_one_way() -> None:
    assert damping_cap(None) == DAMPING_MAX_N_S_PER_M  # no echo yet
    assert damping_cap(math.nan) == DAMPING_MAX_N_S_PER_M
    assert damping_cap(0.0) == DAMPING_MAX_N_S_PER_M
    assert damping_cap(DAMPING_CAP_ROUND_TRIP_S) == DAMPING_MAX_N_S_PER_M
    assert damping_cap(2 * DAMPING_CAP_ROUND_TRIP_S) == pytest.approx(2 * DAMPING_MAX_N_S_PER_M)
    assert damping_cap(1e3) == DAMPING_CAP_CEILING_N_S_PER_M


def test_the_reserve_shrinks_with_the_round_trip_beyond_200_ms_one_way() -> None:
    assert reserve(None) == RESERVE_J  # no echo yet
    assert reserve(math.nan) == RESERVE_J
    assert reserve(0.0) == reserve(0.1) == reserve(DAMPING_CAP_ROUND_TRIP_S) == RESERVE_J
    assert reserve(2 * DAMPING_CAP_ROUND_TRIP_S) == pytest.approx(RESERVE_J / 4)
    values = [reserve(x) for x in np.linspace(0.0, 5.0, 501)]
    assert all(0.0 < b <= a for a, b in itertools.pairwise(values))
    assert rotational_reserve(None) == RESERVE_ROT_J
    assert rotational_reserve(2.0) == pytest.approx(reserve(2.0) * RESERVE_ROT_J / RESERVE_J)
    # what it changes: the same surplus, a smaller part of it kept as a budget
    v = np.array([0.3, 0.0, 0.0])
    small = ImpedancePC(DT, reserve_j=reserve(2.0))
    small.step(0.0, 10.0, v)
    assert small.forgotten_j == pytest.approx(10.0 - reserve(2.0))
    assert small.step(reserve(2.0) + 1e-3, 10.0, v)[0] < 0.0  # RESERVE_J would cover it


def test_a_site_sets_its_controllers_cap_from_the_smoothed_round_trip() -> None:
    from types import SimpleNamespace

    from telemap.core.site_passivity import RTT_SMOOTHING, SitePassivity

    sp = SitePassivity(
        SimpleNamespace(dt_s=DT, passivity="tdpa", site="local"),  # type: ignore[arg-type]
        SimpleNamespace(),  # type: ignore[arg-type]
    )
    pc = sp.impedance_pc
    assert pc is not None
    assert pc.damping_max == DAMPING_MAX_N_S_PER_M
    sp.observe_round_trip(-5)  # a clock glitch: ignored
    assert sp.round_trip_s is None
    for _ in range(20 * RTT_SMOOTHING):
        sp.observe_round_trip(2_000_000_000)  # 1 s one way
    assert sp.round_trip_s == pytest.approx(2.0)
    assert pc.damping_max == pytest.approx(damping_cap(2.0))
    assert pc.reserve_j == pytest.approx(reserve(2.0))  # and the reserve, both ports
    assert sp.rot_pc is not None
    assert sp.rot_pc.reserve_j == pytest.approx(rotational_reserve(2.0))
    assert sp.summary()["reserve_min_j"] == pytest.approx(reserve(2.0), rel=0.05)
    assert sp.summary()["reserve_j"] == RESERVE_J
    sp.observe_round_trip(20_000_000_000)  # one state 10x late moves it by a few percent
    assert pc.damping_max == pytest.approx(damping_cap(2.0), rel=0.05)
    assert sp.summary()["damping_cap_n_s_per_m"] >= damping_cap(2.0)
    assert sp.summary()["damping_cap_base_n_s_per_m"] == DAMPING_MAX_N_S_PER_M
    # a site without the layer keeps none
    plain = SitePassivity(
        SimpleNamespace(dt_s=DT, passivity="none", site="remote"),  # type: ignore[arg-type]
        SimpleNamespace(),  # type: ignore[arg-type]
    )
    plain.observe_round_trip(2_000_000_000)
    assert plain.impedance_pc is None
    assert plain.drift_pc is None


def _rot_site(mode: str = "tdpa", site: str = "local") -> Any:
    """A SitePassivity on a stand-in controller: a fixed wrench, an identity-like Jacobian."""
    from types import SimpleNamespace

    from telemap.core.site_passivity import SitePassivity

    J = np.zeros((6, 7))
    J[:6, :6] = np.eye(6)  # wrench component i acts on joint i
    ctl = SimpleNamespace(
        last_wrench=np.zeros(6),
        model=SimpleNamespace(terms=SimpleNamespace(J=J)),
        limits=SimpleNamespace(torque_max_nm=np.full(7, 87.0)),
        gains=SimpleNamespace(kp=300.0),
    )
    opts = SimpleNamespace(dt_s=DT, passivity=mode, site=site)
    return SitePassivity(opts, ctl), ctl  # type: ignore[arg-type]


def test_the_rotational_port_is_observed_in_every_mode_and_its_energy_sent_with_tdpa() -> None:
    from types import SimpleNamespace

    for mode in ("none", "tdpa"):
        sp, ctl = _rot_site(mode)
        ctl.last_wrench[:] = [0.0, 0.0, 0.0, 0.0, 0.0, 2.0]  # 2 N m about z
        ee = SimpleNamespace(linear_velocity=np.zeros(3), angular_velocity=np.array([0, 0, -0.5]))
        for _ in range(1000):  # the arm turns against the torque: the network takes energy
            sp.coupled(ee, np.zeros(7))
        assert sp.port_rot.in_j == pytest.approx(1.0)  # 2 N m * 0.5 rad/s * 1 s
        assert sp.port_rot.out_j == 0.0
        assert sp.port.in_j == 0.0  # the translational port saw nothing
        assert sp.energy_rot_sent_j == (pytest.approx(1.0) if mode == "tdpa" else 0.0)
        assert sp.summary()["rotation"]["in_j"] == pytest.approx(1.0)


def test_the_rotational_damper_dissipates_exactly_a_deficit_and_never_adds_energy() -> None:
    from types import SimpleNamespace

    from telemap.core.passivity import RESERVE_ROT_J, rotational_damping_cap

    sp, ctl = _rot_site("tdpa", "remote")
    assert sp.rot_pc is not None
    assert sp.rot_pc.damping_max == rotational_damping_cap(None)
    assert sp.offer(0.0, 0.0, 7)  # the peer's stream starts: nothing received yet
    # the network pushes the arm along its turning: energy leaves through this port
    ctl.last_wrench[:] = [0.0, 0.0, 0.0, 0.5, 0.0, 0.0]
    w = np.array([0.2, 0.0, 0.0])
    ee = SimpleNamespace(linear_velocity=np.zeros(3), angular_velocity=w)
    powers = []
    for _ in range(500):
        tau = sp.coupled(ee, np.zeros(7))
        powers.append(float(tau[3] * w[0]))  # the damper's torque is J[3]ᵀ m: on joint 3
    out_rot = sp.port_rot.out_j
    assert out_rot == pytest.approx(0.5 * 0.2 * 0.5)
    assert max(powers) <= 0.0  # it only brakes
    assert min(powers) < 0.0  # and it did act
    assert tau[:3].tolist() == [0.0, 0.0, 0.0]
    assert tau[4:].tolist() == [0.0] * 3
    # with nothing received, it dissipates all that left (the cap permitting)
    dissipated = sp.rot_pc.dissipated_j
    assert dissipated == pytest.approx(out_rot, rel=1e-9)
    assert sp.summary()["rotation"]["dissipated_j"] == dissipated
    # energy received from the peer covers what leaves: the damper stops acting
    assert sp.offer(0.0, 1.0, 7)
    sp.coupled(ee, np.zeros(7))
    assert sp.rot_pc.damping == 0.0
    # and what lies above the rotational reserve is forgotten
    assert sp.rot_pc.forgotten_j == pytest.approx(1.0 - RESERVE_ROT_J - 0.5 * 0.2 * DT, rel=1e-6)


def test_a_decreasing_rotational_energy_refuses_the_state_and_takes_neither_value() -> None:
    sp, _ = _rot_site("tdpa")
    assert sp.offer(1.0, 1.0, 3)
    assert not sp.offer(2.0, 0.5, 3)  # translation rose, rotation fell: refused whole
    assert sp.energy_ref.peer_in_j == 1.0
    assert sp.energy_rot_ref.peer_in_j == 1.0
    assert sp.refused == 1
    assert sp.offer(2.0, 1.5, 3)
    assert sp.offer(0.1, 0.1, 4)  # a restarted peer: a new stream for both
    assert sp.energy_rot_ref.received_j == 0.0
