"""Re-engaging must not yank the operator: the peaks of a re-engagement against the run's
fault-free ones.

Re-engaging: from the tick a hold ends to :data:`REENGAGE_TAIL_S` after ENGAGED again.
Fault-free: every other ENGAGED tick from :data:`WARMUP_S` after the first engagement on
(before the first fault and after each re-engagement's tail). The coupling force is the
law's translational force without the uncoupled arm's own damping (which fades out while
engaging, see :mod:`telemap.local_site.site`).
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from telemap.core.safety import Engagement, Phase
from telemap.core.summary import Peaks
from telemap.robot import ImpedanceController

__all__ = ["REENGAGE_TAIL_S", "WARMUP_S", "ReengagementPeaks"]

REENGAGE_TAIL_S = 0.5
"""A re-engagement's figures run until this long after it is engaged again [s]."""
WARMUP_S = 1.0
"""The fault-free reference starts this long after the first engagement [s] (the operator
starts 0.2 s after it; the first engagement's own transient is not a reference)."""


class ReengagementPeaks:
    """Peak coupling force, torque rate and TCP speed: re-engaging vs fault-free ticks."""

    def __init__(self) -> None:
        self.count = 0
        self.reengage_peaks = Peaks()
        self.fault_free_peaks = Peaks()
        self._reengaging = False
        self._engaged_at_s = math.inf
        self._first_engaged_s = math.inf

    def phase_changed(self, before: Phase, phase: Phase, time_s: float) -> None:
        """Bookkeeping of the re-engagement window at an engagement phase change."""
        if phase is Phase.ENGAGING and before is Phase.HOLDING:
            self.count += 1
            self._reengaging = True
            self._engaged_at_s = math.inf
        elif phase is Phase.ENGAGED:
            self._engaged_at_s = time_s
            self._first_engaged_s = min(self._first_engaged_s, time_s)
        elif phase is Phase.HOLDING:
            self._reengaging = False

    def add(
        self, time_s: float, phase: Phase, ctl: ImpedanceController, uncoupled_force: np.ndarray
    ) -> None:
        """A coupled tick's figures, into the re-engagement or the fault-free peaks."""
        fx, fy, fz = ctl.last_wrench[:3].tolist()
        wrench = math.sqrt(fx * fx + fy * fy + fz * fz)
        ux, uy, uz = uncoupled_force.tolist()
        fx, fy, fz = fx - ux, fy - uy, fz - uz
        force = math.sqrt(fx * fx + fy * fy + fz * fz)
        if self._reengaging and time_s > self._engaged_at_s + REENGAGE_TAIL_S:
            self._reengaging = False
        if self._reengaging:
            peaks = self.reengage_peaks
        elif phase is Phase.ENGAGED and time_s >= self._first_engaged_s + WARMUP_S:
            peaks = self.fault_free_peaks
        else:
            return  # the first engagement and the warm-up
        peaks.add(force, ctl.last_tau_rate_nm_per_s, ctl.last_ee_speed_mps, wrench)

    def summary(self, ctl: ImpedanceController, engagement: Engagement) -> dict[str, Any]:
        """The site summary's ``reengagement``."""
        return {
            "count": self.count,
            **self.reengage_peaks.summary(),
            "fault_free": {
                **self.fault_free_peaks.summary(),
                "definition": (
                    f"engaged ticks from {WARMUP_S:g} s after the first engagement, "
                    f"outside every re-engagement (hold to {REENGAGE_TAIL_S:g} s after "
                    "engaged again)"
                ),
            },
            "torque_rate_limit_nm_per_s": ctl.limits.torque_rate_max_nm_per_s,
            "last_ramp_s": engagement.ramp_s,
        }
