"""One site's passivity layer: its port's observer, its controller, the peer's energy.

The arithmetic is :mod:`telemap.core.passivity` (pure floats); this is what a site does
with it every tick (:class:`telemap.core.tick.SiteCore` holds one :class:`SitePassivity`):

- every coupled tick, observe the port (the law's coupling force and the arm's velocity),
  in every mode, for the summary's energies;
- with ``--passivity tdpa`` (or ``tdpa-damper``): run this side's controller against the
  newest energy the peer sent (the local's damper through Jᵀ, saturated like the law's
  torque; the remote's drift, which shifts the target it tracks, or with ``tdpa-damper``
  a damper like the local's), and send this port's cumulative input energy with the
  state;
- accept the peer's energy only if it does not decrease within one peer incarnation (a new
  incarnation starts a new stream: this port's energies count from there);
- the same for the rotational port (the law's coupling torque and the angular velocity):
  its observer in every mode, with tdpa a rotational damper at both sites, its energy
  sent and checked beside the translational one.

Why the remote's controller shifts its target (``tdpa``) and not its torque
(``tdpa-damper``, the layer of the rounds before): the issue's design, a remote with
position-drift compensation, and measured alike (README, Delay stability). Its first
version added the shift up every tick and rang at rest; that one and five other variants
are described in the README.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from telemap.core.options import SiteOptions
from telemap.core.passivity import (
    DAMPING_CAP_CEILING_N_S_PER_M,
    DAMPING_CAP_ROUND_TRIP_S,
    DAMPING_MAX_N_S_PER_M,
    DRIFT_MAX_M,
    DRIFT_RETURN_M_S,
    RESERVE_J,
    RESERVE_ROT_J,
    ROTATION_SCALE_M2,
    VELOCITY_FLOOR_M_S,
    VELOCITY_FLOOR_RAD_S,
    DriftPC,
    EnergyReference,
    ImpedancePC,
    PortObserver,
    damping_cap,
    reserve,
    rotational_damping_cap,
)
from telemap.robot import CartesianState, ImpedanceController

__all__ = ["SitePassivity"]

RTT_SMOOTHING = 256
"""The damping cap follows the measured round trip through a moving average over about this
many peer states (a quarter of a second at 1 kHz): one late state does not move it."""

FloatArray = np.ndarray


class SitePassivity:
    """The passivity layer of one site (see the module docstring).

    Args:
        opts: The site's options (``passivity``, ``site``, ``dt_s``).
        controller: The site's impedance controller (its wrench, Jacobian, limits).
    """

    def __init__(self, opts: SiteOptions, controller: ImpedanceController) -> None:
        self.ctl = controller
        self.port = PortObserver(opts.dt_s)
        self.mode = opts.passivity
        self.tdpa = opts.passivity != "none"
        self.energy_ref = EnergyReference()
        self._base_out_j = 0.0
        self._base_pc_j = 0.0
        self.impedance_pc: ImpedancePC | None = None
        self.drift_pc: DriftPC | None = None
        self.round_trip_s: float | None = None
        """The measured round trip, smoothed (:meth:`observe_round_trip`) [s]."""
        self.max_cap = DAMPING_MAX_N_S_PER_M
        self.min_reserve = RESERVE_J
        if self.tdpa and (opts.site == "local" or opts.passivity == "tdpa-damper"):
            self.impedance_pc = ImpedancePC(opts.dt_s)
        elif self.tdpa:
            self.drift_pc = DriftPC(opts.dt_s, controller.gains.kp)
        # the rotational port (see telemap.core.passivity): a damper at both sites
        self.port_rot = PortObserver(opts.dt_s)
        self.energy_rot_ref = EnergyReference()
        self._base_out_rot_j = 0.0
        self._base_pc_rot_j = 0.0
        self.rot_pc: ImpedancePC | None = None
        if self.tdpa:
            self.rot_pc = ImpedancePC(
                opts.dt_s,
                damping_max=rotational_damping_cap(None),
                velocity_floor=VELOCITY_FLOOR_RAD_S,
                reserve_j=RESERVE_ROT_J,
            )

    @property
    def energy_sent_j(self) -> float:
        """What this site's state carries: its port's cumulative input energy (0 without tdpa)."""
        return self.port.in_j if self.tdpa else 0.0

    @property
    def energy_rot_sent_j(self) -> float:
        """The same for the rotational port (0 without tdpa)."""
        return self.port_rot.in_j if self.tdpa else 0.0

    @property
    def drift_m(self) -> list[float] | None:
        """The remote controller's drift [m] to subtract from the target, or None."""
        return self.drift_pc.drift_m if self.drift_pc is not None else None

    @property
    def refused(self) -> int:
        """Peer states refused for a decreasing energy (either port's)."""
        return self.energy_ref.refused + self.energy_rot_ref.refused

    @property
    def peer_in_j(self) -> float:
        """The newest accepted peer input energy [J]."""
        return self.energy_ref.peer_in_j

    def observe_round_trip(self, rtt_ns: int) -> None:
        """A round trip measured from a peer state's echo [ns]: smoothed over about
        :data:`RTT_SMOOTHING` states, it sets the controllers' damping cap and reserve
        (:func:`telemap.core.passivity.damping_cap`, :func:`~telemap.core.passivity.reserve`)."""
        if rtt_ns < 0:
            return
        x = rtt_ns * 1e-9
        r = self.round_trip_s
        r = x if r is None else r + (x - r) / RTT_SMOOTHING
        self.round_trip_s = r
        pc = self.impedance_pc or self.drift_pc
        if pc is None:
            return
        cap = damping_cap(r)
        pc.damping_max = cap
        if cap > self.max_cap:
            self.max_cap = cap
        pc.reserve_j = res = reserve(r)
        if res < self.min_reserve:
            self.min_reserve = res
        rot = self.rot_pc
        if rot is not None:  # the same figures, scaled (rotational_damping_cap, _reserve)
            rot.damping_max = ROTATION_SCALE_M2 * cap
            rot.reserve_j = res * (RESERVE_ROT_J / RESERVE_J)

    def offer(self, energy_j: float, energy_rot_j: float, incarnation: int) -> bool:
        """The peer's energies of a new state (translational and rotational port): False if
        either decreased (refuse the state; then neither is taken)."""
        for ref, energy in ((self.energy_ref, energy_j), (self.energy_rot_ref, energy_rot_j)):
            if ref.decreases(energy, incarnation):
                ref.refused += 1
                return False
        self.energy_rot_ref.offer(energy_rot_j, incarnation)
        if self.energy_ref.offer(energy_j, incarnation) == "new":
            self._base_out_j = self.port.out_j
            pc = self.impedance_pc or self.drift_pc
            self._base_pc_j = pc.dissipated_j - pc.forgotten_j if pc is not None else 0.0
            self._base_out_rot_j = self.port_rot.out_j
            rpc = self.rot_pc
            self._base_pc_rot_j = rpc.dissipated_j - rpc.forgotten_j if rpc is not None else 0.0
        return True

    def coupled(self, ee: CartesianState, tau: FloatArray) -> FloatArray:
        """A coupled tick: observe the port; with tdpa, run this side's controller.

        Returns the torque to send: ``tau``, plus the local damper's force through Jᵀ
        (saturated like the law's torque); the remote's drift moves its next target.
        """
        v = ee.linear_velocity
        wrench = self.ctl.last_wrench
        pc_l, pc_r, pc_rot = self.impedance_pc, self.drift_pc, self.rot_pc
        self.port_rot.add(wrench[3:], ee.angular_velocity)
        J = self.ctl.model.terms.J
        damped = False
        if pc_rot is not None:
            out_rot = self.port_rot.out_j - self._base_out_rot_j + self._base_pc_rot_j
            mx, my, mz = pc_rot.step(out_rot, self.energy_rot_ref.received_j, ee.angular_velocity)
            if pc_rot.damping != 0.0:
                tau = tau + J[3] * mx + J[4] * my + J[5] * mz
                damped = True
        if pc_r is not None:
            self.port.add(pc_r.network_force(wrench[:3]), v)
            out = self.port.out_j - self._base_out_j + self._base_pc_j
            pc_r.step(out, self.energy_ref.received_j, v)
        else:
            self.port.add(wrench[:3], v)
            if pc_l is not None:
                out = self.port.out_j - self._base_out_j + self._base_pc_j
                fx, fy, fz = pc_l.step(out, self.energy_ref.received_j, v)
                if pc_l.damping != 0.0:
                    tau = tau + J[0] * fx + J[1] * fy + J[2] * fz
                    damped = True
        if not damped:
            return tau
        limit = self.ctl.limits.torque_max_nm
        return np.asarray(np.clip(tau, -limit, limit))

    def record_values(self) -> tuple[float, ...]:
        """For the recording: this port's E_in, E_out, the controller's dissipation [J], this
        tick's damping α [N s/m] and the drift |d| [m] (0 where the layer has none), then
        the rotational port's E_in, E_out, dissipation [J] and damping β [N m s/rad]."""
        rot, rpc = self.port_rot, self.rot_pc
        rot_values = (
            (rot.in_j, rot.out_j, rpc.dissipated_j, rpc.damping)
            if rpc is not None
            else (rot.in_j, rot.out_j, 0.0, 0.0)
        )
        pc = self.impedance_pc or self.drift_pc
        if pc is None:
            return (self.port.in_j, self.port.out_j, 0.0, 0.0, 0.0, *rot_values)
        drift = self.drift_pc.drift_norm_m if self.drift_pc is not None else 0.0
        return (self.port.in_j, self.port.out_j, pc.dissipated_j, pc.damping, drift, *rot_values)

    def uncoupled(self) -> None:
        """A tick without coupling: the remote's drift starts again from zero."""
        if self.drift_pc is not None:
            self.drift_pc.reset()

    def summary(self) -> dict[str, Any]:
        """This port's energies and the controller's figures (the site summary's ``passivity``)."""
        pc_l, pc_r = self.impedance_pc, self.drift_pc
        pc = pc_l or pc_r
        out: dict[str, Any] = {
            "mode": self.mode,
            "in_j": self.port.in_j,
            "out_j": self.port.out_j,
            "dissipated_j": pc.dissipated_j if pc is not None else 0.0,
            "in_axes_j": list(self.port.in_axes_j),
            "out_axes_j": list(self.port.out_axes_j),
            "peer_in_j": self.energy_ref.peer_in_j,
            "refused_decreasing": self.energy_ref.refused,
        }
        if pc is not None:
            out.update(
                controller="impedance"
                if pc_l is not None
                else "admittance with drift compensation",
                max_damping_n_s_per_m=pc.max_damping,
                active_ticks=pc.active_ticks,
                damping_cap_n_s_per_m=self.max_cap,  # the largest the round trip set
                damping_cap_base_n_s_per_m=DAMPING_MAX_N_S_PER_M,
                damping_cap_round_trip_s=DAMPING_CAP_ROUND_TRIP_S,
                damping_cap_ceiling_n_s_per_m=DAMPING_CAP_CEILING_N_S_PER_M,
                velocity_floor_m_s=VELOCITY_FLOOR_M_S,
                reserve_j=RESERVE_J,
                reserve_min_j=self.min_reserve,  # the smallest the round trip set
                forgotten_j=pc.forgotten_j,
            )
        rot = self.port_rot
        out["rotation"] = {
            "in_j": rot.in_j,
            "out_j": rot.out_j,
            "dissipated_j": self.rot_pc.dissipated_j if self.rot_pc is not None else 0.0,
            "in_axes_j": list(rot.in_axes_j),
            "out_axes_j": list(rot.out_axes_j),
            "peer_in_j": self.energy_rot_ref.peer_in_j,
            "refused_decreasing": self.energy_rot_ref.refused,
        }
        if self.rot_pc is not None:
            out["rotation"].update(
                controller="impedance",
                max_damping_n_m_s_per_rad=self.rot_pc.max_damping,
                active_ticks=self.rot_pc.active_ticks,
                damping_cap_n_m_s_per_rad=ROTATION_SCALE_M2 * self.max_cap,
                velocity_floor_rad_s=VELOCITY_FLOOR_RAD_S,
                reserve_j=RESERVE_ROT_J,
                reserve_min_j=self.min_reserve * (RESERVE_ROT_J / RESERVE_J),
                forgotten_j=self.rot_pc.forgotten_j,
            )
        if pc_r is not None:
            out["drift"] = {
                "max_m": pc_r.max_drift_m,
                "final_m": pc_r.drift_norm_m,
                "cap_m": DRIFT_MAX_M,
                "return_m_per_s": DRIFT_RETURN_M_S,
            }
        return out
