"""Time Domain Passivity (``--passivity tdpa``): observers and energy-reference controllers.

The coupling of the two sites (both impedance controllers tracking each other's delayed
pose, the channel in between) is a two-port network: at each port the arm moves with
velocity v and the network pushes it with the coupling force f (the law's translational
force, eq. 2). The power flowing from the arm **into** the network is P = −f·v. The
network is passive when it never gives out more energy than it was given; a delay (and
the position-position architecture's spring acting on a delayed target) breaks that.

Observers (:class:`PortObserver`), one per port, per Cartesian translational axis i,
integrated every tick (dt)::

    E_in,i  += max(−f_i v_i, 0) dt        E_out,i += max(f_i v_i, 0) dt

E_in = Σ_i E_in,i and E_out = Σ_i E_out,i (in − out is the port's net energy whatever the
split; splitting per axis only makes both gross flows larger, so the condition below stays
sufficient). Each site sends its cumulative E_in with its state
(``EEState.passivity_energy_j``), so the peer has it delayed by the channel.

Energy-reference passivity controllers (Ryu, Artigas, Preusche 2010): at each port, with
E_in^peer the newest received peer input energy and E_pc what this port's controller
dissipated so far, the network is passive as long as::

    E_out(k) ≤ E_in^peer(k − D) + E_pc(k − 1)

and when it is not, the controller dissipates exactly the deficit
W = E_out − E_in^peer − E_pc with a variable damper:

- local (operator) side, impedance type (:class:`ImpedancePC`): a force f_pc = −α v added
  to the coupling force, α = W / (dt |v|²);
- remote (robot) side, admittance type with position-drift compensation
  (:class:`DriftPC`): the same damper, acting on the remote's reference instead of its
  torque: while the port is in deficit the target the remote tracks is moved back along
  the arm's velocity by d = α v / kp, so the coupling spring's force changes by −kp d =
  −α v, the damping force. When the deficit is paid, the shift left is the remote's
  position drift (it no longer tracks the mapped pose); while the port has energy to
  spare and the controller has dissipated more than it gave back, d is brought back to
  zero as fast as that surplus pays for it (at most :data:`DRIFT_RETURN_M_S`), so the
  remote ends where the mapping puts it.

  An earlier version added that shift up every tick (d += α v / kp, sized to absorb one
  tick's deficit but kept afterwards), the textbook admittance-type step; in this soft
  (kp = 300 N/m) coupling a kept offset is a preload, and the remote rang at rest at
  200 ms one way (40 mm/s at the end of the rest window, its drift flipping between
  ±5 cm with the sign of the velocity). Setting the shift instead of adding to it came to
  rest like the damper (README, Delay stability).

A bounded reserve (an energy tank with an upper level, as in Franken, Stramigioli, Misra,
Secchi, Macchelli 2011): the surplus a port may still give, E_in^peer + E_pc − E_out, is
kept at most :data:`RESERVE_J` (smaller beyond a 0.42 s round trip: :func:`reserve`);
what lies above is forgotten (counted in ``forgotten_j``, as if the network had dissipated
it), which only makes the condition stricter, so the network stays passive. Without it
the energy a delayed position-position coupling absorbs while the operator drags the arm
against the lagging peer (8 J in a 1.5 s reach at 200 ms one way) becomes a budget the
remote may later give back as an oscillation: the arms left alone after the hand lets go
rang for 7 s at 200 ms one way with the unbounded reference, and came to rest within
about 2 s with 0.05 J.

Limits (in the site summary): α ≤ :func:`damping_cap` of the measured round trip
(:data:`DAMPING_MAX_N_S_PER_M` up to :data:`DAMPING_CAP_ROUND_TRIP_S`, in proportion beyond,
at most :data:`DAMPING_CAP_CEILING_N_S_PER_M`); the speed in the
division is at least :data:`VELOCITY_FLOOR_M_S` (below it the damper dissipates less than
the deficit, and the rest stays a deficit for the next ticks: no division by a vanishing
velocity); |d| ≤ :data:`DRIFT_MAX_M` per axis.

Rotation is a second port of the same kind, per rotational axis: the law's coupling torque
m (eq. 2's orientation part) and the hand's angular velocity ω, P = −m·ω, its own observer,
its own cumulative input energy in the state (``EEState.passivity_energy_rot_j``), and an
impedance-type controller (a rotational damper m_pc = −β ω) at both sites (the
remote's reference orientation is not shifted: an orientation drift is not offered). Its
limits follow the translational ones scaled by the ratio of the paper's gains kpr/kp
(:data:`ROTATION_SCALE_M2`, 0.05 m²): the cap β ≤ 0.05 m² × :func:`damping_cap` (10 N m
s/rad up to a 0.42 s round trip, at most 100: β dt / I = 1.2 at the Panda's smallest
rotational inertia at the hand, about 0.08 kg m², still inside the explicit damper's limit
of 2), the reserve :data:`RESERVE_ROT_J` and the speed floor
:data:`VELOCITY_FLOOR_RAD_S`. The two ports are kept apart (rather than one six-axis
port) so that the translational layer acts exactly as it does without a rotation in the
task, and a rotation cannot spend what a translation was given.

Everything here is a few float operations a tick, on Python floats (no arrays, no I/O).
"""

from __future__ import annotations

import math
from typing import Any

MODES = ("none", "tdpa", "tdpa-damper")
"""What ``--passivity`` chooses: the plain coupling; the TDPA layer, an impedance-type
controller (a damper, :class:`ImpedancePC`) at the local port and the admittance-type
controller with position-drift compensation (:class:`DriftPC`) at the remote port; or
the same layer with a damper at the remote too (the layer of the rounds before, kept to
compare)."""
DAMPING_MAX_N_S_PER_M = 200.0
"""Largest damping α a passivity controller applies [N s/m] up to a round trip of
:data:`DAMPING_CAP_ROUND_TRIP_S` (the remote's braking kv: τ = m / α ≈ 25 ms at the Panda's
~5 kg effective mass, far from the 1 kHz loop's limit) ..."""
DAMPING_CAP_ROUND_TRIP_S = 0.42
"""... (200 ms one way and the few milliseconds a round trip adds to the two delays), and in
proportion to the round trip beyond it (:func:`damping_cap`; 950 N s/m at 1 s one way).
A capped damper dissipates less than the deficit, and what it leaves is energy the channel
generates: the longer the delay, the larger the deficits a delayed spring builds per
cycle. With 200 N s/m at 1 s one way the controllers sat at their cap on 85-95 % of the
ticks of a free-space run, the arms still rang after 16 s, and over 60 s the channel
generated +0.7 to +1.0 J (2 of 3 seeds); with the cap at 1000 N s/m the same 25 s trials
stayed at -2.5 J and came to rest within 13 s. Up to 200 ms one way nothing changes; at
600 ms-1 s pick-and-place rings a little longer at rest (README, Delay stability)."""
DAMPING_CAP_CEILING_N_S_PER_M = 2000.0
"""The cap never exceeds this [N s/m]: α dt / m = 0.4 at 5 kg and 1 kHz, well inside the
explicit damper's stability limit of 2."""


def damping_cap(round_trip_s: float | None) -> float:
    """The damping cap at this measured round trip [N s/m] (None: not measured yet, the base
    :data:`DAMPING_MAX_N_S_PER_M`)."""
    if round_trip_s is None or not round_trip_s > DAMPING_CAP_ROUND_TRIP_S:  # also NaN
        return DAMPING_MAX_N_S_PER_M
    scaled = DAMPING_MAX_N_S_PER_M * round_trip_s / DAMPING_CAP_ROUND_TRIP_S
    return min(scaled, DAMPING_CAP_CEILING_N_S_PER_M)


ROTATION_SCALE_M2 = 0.05
"""The rotational port's damping cap and reserve are the translational ones times this
[m²]: the paper's kpr / kp (15 N m/rad over 300 N/m)."""


def rotational_damping_cap(round_trip_s: float | None) -> float:
    """The rotational damper's cap at this measured round trip [N m s/rad]:
    :data:`ROTATION_SCALE_M2` × :func:`damping_cap`."""
    return ROTATION_SCALE_M2 * damping_cap(round_trip_s)


VELOCITY_FLOOR_RAD_S = 5e-3
"""The angular speed a rotational deficit is divided by is at least this [rad/s] (the
translational floor over the 0.22 m that √:data:`ROTATION_SCALE_M2` stands for)."""
VELOCITY_FLOOR_M_S = 1e-3
"""The speed a deficit is divided by is at least this [m/s]."""
RESERVE_J = 0.05
"""Largest surplus a port keeps [J] (the spring energy of 1.8 cm of stretch at kp = 300 N/m)
up to a round trip of :data:`DAMPING_CAP_ROUND_TRIP_S`, smaller beyond it
(:func:`reserve`): see the module docstring."""
RESERVE_ROT_J = ROTATION_SCALE_M2 * 0.05
"""Largest surplus the rotational port keeps [J] (2.5 mJ: the spring energy of 1° of twist
at kpr = 15 N m/rad), scaled like :data:`RESERVE_J` (:func:`rotational_reserve`)."""


def reserve(round_trip_s: float | None) -> float:
    """The reserve at this measured round trip [J] (None: not measured yet, the base
    :data:`RESERVE_J`): the base up to :data:`DAMPING_CAP_ROUND_TRIP_S`, then the base times
    (that round trip / the measured one)² (6 mJ at 600 ms one way, 2 mJ at 1 s).

    What a port may give out ahead of its peer's energy is refilled whenever the peer's
    port takes energy in, so a small oscillation whose losses the reserve covers goes on:
    with 0.05 J at 1 s one way, 4 of 18 pick-and-place trials at 600 ms-1 s still rang at
    16-19 mm/s at the end of their rest window (the remote at 0.92 Hz, 2-3 mm, losing 1-2
    mW; its controller idle, the local's damper acting on half the ticks); with 5 mJ the
    six trials at 1 s came to rest within 3.8-5.7 s (README, Delay stability). Up to 200
    ms one way nothing changes."""
    if round_trip_s is None or not round_trip_s > DAMPING_CAP_ROUND_TRIP_S:  # also NaN
        return RESERVE_J
    return RESERVE_J * (DAMPING_CAP_ROUND_TRIP_S / round_trip_s) ** 2


def rotational_reserve(round_trip_s: float | None) -> float:
    """The rotational port's reserve at this measured round trip [J]: :data:`RESERVE_ROT_J`
    scaled as :func:`reserve`."""
    return reserve(round_trip_s) * (RESERVE_ROT_J / RESERVE_J)


DRIFT_MAX_M = 0.05
"""Largest remote drift per axis [m]."""
DRIFT_RETURN_M_S = 1.0
"""Fastest drift compensation [m/s]: fast enough that what limits the return is the energy
surplus that pays for it, not the rate. At 20 mm/s the held drift kept the remote off the
mapped pose for longer than the damper would: the diffeomorphic mapping's tracking error
at 10 / 20 ms one way grew by +10.2 / +15.3 % over the plain coupling's (100 mm/s: +6.2 /
+10.7 %; 1 m/s: +5.3 / +9.6 %, five trials each)."""


class PortObserver:
    """Passivity observer of one port, per axis: three translational (force [N], velocity
    [m/s]) or three rotational ones (torque [N m], angular velocity [rad/s]); see the module
    docstring.

    Args:
        dt_s: Control period [s].
    """

    __slots__ = ("_dt", "in_axes_j", "out_axes_j")

    def __init__(self, dt_s: float) -> None:
        self._dt = dt_s
        self.in_axes_j = [0.0, 0.0, 0.0]
        self.out_axes_j = [0.0, 0.0, 0.0]

    def add(self, force_n: Any, velocity_m_s: Any) -> None:
        """One tick: the network's force on the arm [N] and the arm's velocity [m/s] (3 each,
        anything with ``tolist`` or a sequence)."""
        f = force_n.tolist() if hasattr(force_n, "tolist") else force_n
        v = velocity_m_s.tolist() if hasattr(velocity_m_s, "tolist") else velocity_m_s
        dt = self._dt
        for i in range(3):
            p = f[i] * v[i]  # power out of the network into the arm
            if p > 0.0:
                self.out_axes_j[i] += p * dt
            else:
                self.in_axes_j[i] -= p * dt

    @property
    def in_j(self) -> float:
        """Energy that entered the network at this port [J] (non-decreasing)."""
        a, b, c = self.in_axes_j
        return a + b + c

    @property
    def out_j(self) -> float:
        """Energy that left the network at this port [J] (non-decreasing)."""
        a, b, c = self.out_axes_j
        return a + b + c


class ImpedancePC:
    """Energy-reference passivity controller, impedance type (the local, operator side; at
    both sites for the rotational port, with torques, angular velocities and N m s/rad).

    Args:
        dt_s: Control period [s].
        damping_max: α's cap [N s/m].
        velocity_floor: Least speed a deficit is divided by [m/s].
        reserve_j: Largest surplus kept [J] (``math.inf``: the unbounded reference).
    """

    def __init__(
        self,
        dt_s: float,
        damping_max: float = DAMPING_MAX_N_S_PER_M,
        velocity_floor: float = VELOCITY_FLOOR_M_S,
        reserve_j: float = RESERVE_J,
    ) -> None:
        self._dt = dt_s
        self.damping_max = damping_max
        self.velocity_floor = velocity_floor
        self.reserve_j = reserve_j
        self.forgotten_j = 0.0
        """The surplus above the reserve, forgotten so far [J]."""
        self.dissipated_j = 0.0
        self.max_damping = 0.0
        self.active_ticks = 0
        self.damping = 0.0
        self.force_n = [0.0, 0.0, 0.0]

    def step(self, out_j: float, peer_in_j: float, velocity_m_s: Any) -> list[float]:
        """The damping force of this tick [N] (3,): zero unless the port is in deficit.

        Args:
            out_j: This port's E_out, this tick included [J].
            peer_in_j: The peer port's E_in as received (delayed) [J].
            velocity_m_s: The arm's velocity [m/s] (3,).
        """
        f = self.force_n
        deficit = out_j - peer_in_j - self.dissipated_j + self.forgotten_j
        if deficit < -self.reserve_j:  # a surplus above the reserve is forgotten
            self.forgotten_j -= deficit + self.reserve_j
            deficit = -self.reserve_j
        if not deficit > 0.0:  # also NaN: never act on a bad number
            f[0] = f[1] = f[2] = 0.0
            self.damping = 0.0
            return f
        vx, vy, vz = velocity_m_s.tolist() if hasattr(velocity_m_s, "tolist") else velocity_m_s
        v2 = vx * vx + vy * vy + vz * vz
        floor2 = self.velocity_floor * self.velocity_floor
        alpha = min(deficit / (self._dt * max(v2, floor2)), self.damping_max)
        self.damping = alpha
        self.dissipated_j += alpha * v2 * self._dt
        self.active_ticks += 1
        if alpha > self.max_damping:
            self.max_damping = alpha
        f[0], f[1], f[2] = -alpha * vx, -alpha * vy, -alpha * vz
        return f


class DriftPC:
    """Energy-reference passivity controller, admittance type with position-drift
    compensation (the remote, robot side); see the module docstring.

    The remote tracks its mapped target minus :attr:`drift_m`. The coupling force the law
    gives with that target is f = f_c − kp d (f_c: the network's force without the
    controller, which the observer sees: :meth:`network_force`); the controller absorbs
    kp d·v dt a tick (:meth:`step` counts it, negative when it gives energy back). In
    deficit W it sets d = α v / kp with the damper's α = W / (dt max(|v|, floor)²) (at most
    the damping cap), acting from the next tick on; out of deficit it keeps d and brings it
    back toward zero (:meth:`_compensate`).

    Args:
        dt_s: Control period [s].
        kp: The coupling stiffness [N/m] (the law's translational kp).
        damping_max, velocity_floor, reserve_j: As for :class:`ImpedancePC`.
        drift_max: |d| cap per axis [m].
        drift_return: Fastest drift compensation [m/s].
    """

    def __init__(
        self,
        dt_s: float,
        kp: float,
        damping_max: float = DAMPING_MAX_N_S_PER_M,
        velocity_floor: float = VELOCITY_FLOOR_M_S,
        reserve_j: float = RESERVE_J,
        drift_max: float = DRIFT_MAX_M,
        drift_return: float = DRIFT_RETURN_M_S,
    ) -> None:
        self._dt = dt_s
        self.kp = kp
        self.damping_max = damping_max
        self.velocity_floor = velocity_floor
        self.reserve_j = reserve_j
        self.forgotten_j = 0.0
        self.drift_max = drift_max
        self.drift_return = drift_return
        self.drift_m = [0.0, 0.0, 0.0]
        self.dissipated_j = 0.0
        self.damping = 0.0  # this tick's α [N s/m] (kept as the drift step), for the record
        self.max_damping = 0.0
        self.max_drift_m = 0.0
        self.active_ticks = 0
        self._fc = [0.0, 0.0, 0.0]

    def network_force(self, force_n: Any) -> list[float]:
        """f_c = f + kp d: the law's force [N] without this controller's drift."""
        fx, fy, fz = force_n.tolist() if hasattr(force_n, "tolist") else force_n
        d, kp, fc = self.drift_m, self.kp, self._fc
        fc[0], fc[1], fc[2] = fx + kp * d[0], fy + kp * d[1], fz + kp * d[2]
        return fc

    def reset(self) -> None:
        """Uncoupled: the target is not used, the drift is gone (the energies stay)."""
        d = self.drift_m
        d[0] = d[1] = d[2] = 0.0

    def step(self, out_j: float, peer_in_j: float, velocity_m_s: Any) -> list[float]:
        """Count this tick's absorption by the drift in effect, then the drift for the next
        tick [m] (3,) (see the class docstring).

        Args:
            out_j: This port's E_out from :meth:`network_force`, this tick included [J].
            peer_in_j: The peer port's E_in as received (delayed) [J].
            velocity_m_s: The arm's velocity [m/s] (3,).
        """
        vx, vy, vz = velocity_m_s.tolist() if hasattr(velocity_m_s, "tolist") else velocity_m_s
        d, kp, dt = self.drift_m, self.kp, self._dt
        self.dissipated_j += kp * (d[0] * vx + d[1] * vy + d[2] * vz) * dt
        w = peer_in_j - out_j + self.dissipated_j - self.forgotten_j  # what it may still give
        if not math.isfinite(w):
            return d
        if w > self.reserve_j:  # a surplus above the reserve is forgotten
            self.forgotten_j += w - self.reserve_j
            w = self.reserve_j
        v2 = vx * vx + vy * vy + vz * vz
        self.damping = 0.0
        if w < 0.0:
            speed = math.sqrt(max(v2, self.velocity_floor * self.velocity_floor))
            alpha = min(-w / (dt * speed * speed), self.damping_max)
            self.damping = alpha
            step = alpha / kp  # kp d = α v: the damping force, through the reference
            for i, v in enumerate((vx, vy, vz)):
                d[i] = min(max(step * v, -self.drift_max), self.drift_max)
            self.active_ticks += 1
            if alpha > self.max_damping:
                self.max_damping = alpha
        elif d[0] or d[1] or d[2]:
            self._compensate(min(w, self.dissipated_j), (vx, vy, vz))
        m = max(abs(d[0]), abs(d[1]), abs(d[2]))
        if m > self.max_drift_m:
            self.max_drift_m = m
        return d

    def _compensate(self, budget_j: float, v: tuple[float, float, float]) -> None:
        """Bring d toward zero by at most :attr:`drift_return` dt, if the energy it costs next
        tick (kp d·v dt getting smaller) fits in ``budget_j``."""
        d, kp, dt = self.drift_m, self.kp, self._dt
        n = math.sqrt(d[0] * d[0] + d[1] * d[1] + d[2] * d[2])
        shrink = min(1.0, self.drift_return * dt / n)
        cost = kp * shrink * (d[0] * v[0] + d[1] * v[1] + d[2] * v[2]) * dt
        if cost > budget_j:
            if cost <= 0.0:
                return
            shrink *= max(budget_j, 0.0) / cost
        for i in range(3):
            d[i] -= shrink * d[i]

    @property
    def drift_norm_m(self) -> float:
        """|d| now [m]."""
        d = self.drift_m
        return math.sqrt(d[0] * d[0] + d[1] * d[1] + d[2] * d[2])


class EnergyReference:
    """The peer's input energy as received: non-decreasing per peer incarnation.

    :meth:`offer` accepts a value no smaller than the last accepted one of the same
    incarnation; a new incarnation (a restarted peer) starts a new stream, and this port's
    own figures are taken relative to that moment (:attr:`base_out_j`,
    :attr:`base_dissipated_j`, set by the caller from :meth:`offer`'s result).
    """

    def __init__(self) -> None:
        self.incarnation: int | None = None
        self.peer_in_j = 0.0
        self.base_peer_j = 0.0
        self.refused = 0

    def decreases(self, energy_j: float, incarnation: int) -> bool:
        """Whether :meth:`offer` would refuse this value (changes nothing)."""
        return incarnation == self.incarnation and not energy_j >= self.peer_in_j

    def offer(self, energy_j: float, incarnation: int) -> str:
        """``"ok"``, ``"new"`` (a new stream, rebased here) or ``"decreasing"`` (refused)."""
        if incarnation != self.incarnation:
            self.incarnation = incarnation
            self.base_peer_j = energy_j
            self.peer_in_j = energy_j
            return "new"
        if not energy_j >= self.peer_in_j:
            self.refused += 1
            return "decreasing"
        self.peer_in_j = energy_j
        return "ok"

    @property
    def received_j(self) -> float:
        """The peer's input energy since this stream started [J]."""
        return self.peer_in_j - self.base_peer_j
