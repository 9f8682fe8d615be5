"""What a site reports when it stops: tracking error, percentiles, its ``<site>.json``."""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any

import numpy as np


class TrackingError:
    """The distance [m] between the end effector and the mapped peer position, while engaged.

    :meth:`add` is a few float operations (it runs every tick); :attr:`rms_m`,
    :attr:`max_m` and :attr:`last_m` are NaN until a sample was added.
    """

    def __init__(self) -> None:
        self._sq_sum = 0.0
        self._n = 0
        self._max = 0.0
        self.last_m = math.nan
        """The newest error [m]: at the end of a run that came to rest, the position drift
        the coupling (and a passivity layer) left between the two sites."""

    def add(self, err_m: float) -> None:
        """Count one tick's error [m]."""
        self._sq_sum += err_m * err_m
        self._n += 1
        self.last_m = err_m
        if err_m > self._max:
            self._max = err_m

    @property
    def rms_m(self) -> float:
        """Root mean square of the errors [m]."""
        return math.sqrt(self._sq_sum / self._n) if self._n else math.nan

    @property
    def max_m(self) -> float:
        """Largest error [m]."""
        return self._max if self._n else math.nan


def dropped_both_ways(incoming: dict[str, int], outgoing: dict[str, int]) -> dict[str, int]:
    """Dropped messages per reason, summed over both directions of the link."""
    dropped = dict(incoming)
    for reason, k in outgoing.items():
        dropped[reason] = dropped.get(reason, 0) + k
    return dropped


class Percentiles:
    """A bounded sample of values for p50/p99 (keeps every value up to ``capacity``)."""

    def __init__(self, capacity: int = 1 << 20) -> None:
        self._values = np.empty(capacity)
        self._n = 0

    def add(self, value: float) -> None:
        if self._n < len(self._values):
            self._values[self._n] = value
            self._n += 1

    def summary(self, scale: float = 1.0, *, start: int = 0) -> dict[str, float]:
        """p50, p99, max and count of the values from index ``start`` on ({} if none)."""
        if self._n <= start:
            return {}
        v = self._values[start : self._n] * scale
        return {
            "p50": float(np.percentile(v, 50)),
            "p99": float(np.percentile(v, 99)),
            "max": float(v.max()),
            "n": int(self._n),
        }


def write_summary(path: Path | None, summary: dict[str, Any]) -> None:
    """Write a site's summary as JSON (NaN written as null)."""
    if path is None:
        return
    path.parent.mkdir(parents=True, exist_ok=True)

    def clean(v: Any) -> Any:
        if isinstance(v, float) and not math.isfinite(v):
            return None
        if isinstance(v, dict):
            return {k: clean(x) for k, x in v.items()}
        if isinstance(v, (list, tuple)):
            return [clean(x) for x in v]
        if isinstance(v, np.generic):
            return clean(v.item())
        return v

    path.write_text(json.dumps(clean(summary), indent=2) + "\n")


NOT_RESULTS = ("timing", "link.incarnation", "link.peer_incarnation")
"""The parts of a site's summary that are not results: the loop's wall-clock figures and
the processes' random identities. With ``--clock lockstep`` everything else is the same in
every run of the same options and seeds (:func:`results_of`)."""


def results_of(summary: dict[str, Any]) -> dict[str, Any]:
    """A site's summary without :data:`NOT_RESULTS`: what a lockstep run reproduces."""
    out = dict(summary)
    for path in NOT_RESULTS:
        head, _, leaf = path.rpartition(".")
        if not head:
            out.pop(leaf, None)
        elif isinstance(out.get(head), dict):
            out[head] = {k: v for k, v in out[head].items() if k != leaf}
    return out


OSCILLATION_CUTOFF_HZ = 2.0
"""Velocity power above this frequency counts as oscillation [Hz] (the task's own motion
of a few seconds a move lies well below it)."""


STABILITY_CUTOFF_HZ = 1.0
"""The stability index's cutoff [Hz]: the virtual operator's moves take a second or more
(at 0 ms a pick-and-place keeps about 5 % of its velocity power above it); the plain
coupling's delay oscillation (about 1 Hz at 200 ms one way) puts a fifth of it there."""
STABILITY_INDEX_MAX = 0.10
"""A site whose :func:`stability_of` index exceeds this is oscillating (unless the
oscillation dies out: :data:`STABILITY_DECAY_MAX`)."""
STABILITY_DECAY_MAX = 0.5
"""... an oscillation whose envelope falls to less than this (last quarter of the coupled
time over the first) is a transient dying out, not an instability: the free-space case's
arms ringing down after the hand let go (growth 0.2 with ``--passivity tdpa`` at 200 ms
one way, against 4-5 for the plain coupling's growing oscillation)."""
STABILITY_GROWTH_MAX = 2.0
"""... and one whose oscillation's envelope grows by more than this (last quarter of the
coupled time over the first) while above half the index threshold, too."""
REST_BIN_S = 0.5
"""Bin of a site's rest envelope (:func:`rest_envelope`) [s]."""
REST_SKIP_S = 1.0
"""The rest window starts this long after the operator stopped driving (its plan done, or
the hand let go) plus one round trip [s]: the last move's own ringing and the peer's
delayed answer to it are not yet rest."""
REST_MIN_S = 4.0
"""A rest window shorter than this gives no verdict of its own [s] (then the whole-run
index and growth decide): the coupling's own mode (1.25 Hz, ζ ≈ 0.13) dies out with a
time constant of about 1 s, and a 2 s window called a plain ring-down at 0-100 ms
unstable in 1-2 of 3 free-space trials (15-22 mm/s at its end) ..."""
REST_ROUND_TRIPS = 8.0
"""... nor one shorter than this many round trips: a delayed coupling rings with a period
of one to two round trips (1.33 Hz at 200 ms one way, 1.0 Hz at 400 ms), and it dies out
over cycles, not seconds, so the window's first and last second must be several periods
apart (:func:`rest_window_s`)."""
REST_TREND_S = 1.0
"""The slow motion :func:`rest_envelope` removes: a centred moving average this long [s] ..."""
REST_TREND_ROUND_TRIPS = 2.0
"""... or this many round trips if longer (:func:`rest_trend_s`): an average of length L
passes an oscillation of period P by 1 − sinc(L/P), so a 1 s average would hide most of a
0.5 Hz ringing (×0.36), which a 1 s one-way delay rings at; two round trips pass every
period up to two round trips whole."""
REST_MARGIN_S = 0.5
"""What :func:`rest_run_s` adds for the measured round trip's ticks of processing and the
last whole bin [s]."""
REST_SETTLED_M_S = 0.015
"""At rest, an arm whose oscillating velocity (RMS over the window's last second, slow
motion removed) still exceeds this [m/s] is unstable: about a 3 mm oscillation at 1 Hz."""
REST_GROWTH_FLOOR_M_S = 0.005
"""... and one whose oscillation grows over the window (last second above the first),
above this floor [m/s] (about 1 mm at 1 Hz; below it the arm is at rest)."""
CHANNEL_ENERGY_MAX_J = 0.5
"""The channel generated energy (both coupling wrenches' work on their arms, summed, less
what the passivity layer's impedance-type dampers dissipated beside them — they are part
of the network — more than this [J]): the coupling is not passive, whatever the index."""


def stability_of(velocity_m_s: np.ndarray, rate_hz: float) -> dict[str, float]:
    """The stability index of one end effector (see :data:`STABILITY_CUTOFF_HZ`).

    ``index`` is the share of the velocity power above :data:`STABILITY_CUTOFF_HZ` and
    ``envelope_growth`` the growth of that part (:func:`oscillation_index` with this
    cutoff); NaN with fewer than 64 samples.
    """
    o = oscillation_index(velocity_m_s, rate_hz, cutoff_hz=STABILITY_CUTOFF_HZ)
    return {"index": o["share_above_2hz"], "envelope_growth": o["envelope_growth"]}


def site_unstable(index: float, growth: float) -> bool:
    """The documented threshold on one site's index (NaN: not enough samples, stable)."""
    if index > STABILITY_INDEX_MAX:
        return not growth < STABILITY_DECAY_MAX  # NaN growth: no verdict of decay
    return index > 0.5 * STABILITY_INDEX_MAX and growth > STABILITY_GROWTH_MAX


def measured_round_trip_s(site: dict[str, Any]) -> float | None:
    """A site summary's measured round trip (p50) [s], None if no peer answered."""
    rtt = (site.get("round_trip_ms") or {}).get("p50")
    return float(rtt) / 1e3 if isinstance(rtt, (int, float)) and math.isfinite(rtt) else None


def rest_trend_s(round_trip_s: float | None) -> float:
    """The moving average :func:`rest_envelope` removes at this round trip [s] (None or NaN:
    not measured, :data:`REST_TREND_S`)."""
    if round_trip_s is None or not math.isfinite(round_trip_s):
        return REST_TREND_S
    return max(REST_TREND_S, REST_TREND_ROUND_TRIPS * round_trip_s)


def rest_envelope(
    velocity_m_s: np.ndarray,
    time_s: np.ndarray,
    rate_hz: float,
    bin_s: float = REST_BIN_S,
    trend_s: float = REST_TREND_S,
) -> dict[str, Any]:
    """The oscillating part of an end effector's velocity, as an RMS per time bin.

    The velocity samples (n, 3) at ``rate_hz`` taken at ``time_s`` [s] (gaps allowed: a
    hold) minus their moving average over ``trend_s`` (slow motion, a creep toward rest,
    drops out; with 1 s an oscillation at 1 Hz passes unchanged, at 1.25 Hz ×1.18, at 2 Hz
    ×1.0, at 0.5 Hz ×0.36: a site passes :func:`rest_trend_s` of its round trip), and of
    that the RMS of the three axes in bins of ``bin_s`` of time:
    ``{"bin_s", "first_bin", "trend_s", "rms_m_s"}``, bin i covering [(first_bin + i) bin_s,
    (first_bin + i + 1) bin_s), NaN where a bin has no sample. Empty with fewer samples
    than ``trend_s``. The average is centred, so the bins start and end ``trend_s / 2``
    inside the run: a rest window's last span ends that much before the run does (2 s at
    1 s one way; :func:`rest_verdict` judges the oscillation then, a little earlier, which
    only makes it stricter on one dying out). The times are the site's own clock; a run's
    two sites share it in lockstep and start within a few hundred ms of each other in real
    time.
    """
    k = round(trend_s * rate_hz) | 1  # odd: a centred average
    n = len(velocity_m_s)
    if n < k:
        return {"bin_s": bin_s, "first_bin": 0, "trend_s": trend_s, "rms_m_s": []}
    c = np.cumsum(np.vstack([np.zeros((1, 3)), velocity_m_s]), axis=0)
    mean = (c[k:] - c[:-k]) / k
    h = k // 2
    hp2 = ((velocity_m_s[h : h + len(mean)] - mean) ** 2).sum(axis=1)
    bins = np.floor(time_s[h : h + len(mean)] / bin_s).astype(np.int64)
    first = int(bins[0])
    idx = bins - first
    count = np.bincount(idx)
    total = np.bincount(idx, weights=hp2)
    with np.errstate(invalid="ignore", divide="ignore"):
        rms = np.sqrt(total / count)
    return {
        "bin_s": bin_s, "first_bin": first, "trend_s": trend_s, "rms_m_s": [float(x) for x in rms]
    }  # fmt: skip


def rest_window_s(round_trip_s: float) -> float:
    """The shortest rest window that decides at this round trip [s]: :data:`REST_MIN_S`, or
    :data:`REST_ROUND_TRIPS` round trips if longer."""
    return max(REST_MIN_S, REST_ROUND_TRIPS * max(0.0, round_trip_s))


def rest_run_s(round_trip_s: float) -> float:
    """How long a run must go on after its operator's plan ended for the rest window to
    decide [s]: :data:`REST_SKIP_S` and one round trip before the window, the window
    (:func:`rest_window_s`), and :data:`REST_MARGIN_S`. ``telemap experiment`` ends a trial
    of a sweep with ``until = "rest"`` this long after the plan (at its nominal round trip).
    """
    return REST_SKIP_S + round_trip_s + rest_window_s(round_trip_s) + REST_MARGIN_S


def rest_verdict(
    envelopes: dict[str, dict[str, Any]],
    start_s: float,
    end_s: float,
    min_window_s: float = REST_MIN_S,
    span_s: float = 1.0,
) -> dict[str, Any] | None:
    """Whether the arms come to rest once nothing drives them (None: window too short).

    ``envelopes`` per site (:func:`rest_envelope`); the window is [``start_s``,
    ``end_s``) [s] and decides only if it lasts ``min_window_s`` (:func:`rest_window_s`).
    Per site, ``first`` and ``last`` are the oscillating velocity's RMS over the window's
    first and last ``span_s`` (a second, or a round trip if longer: half a period of the
    slowest ringing) [m/s]; a site is unstable when ``last`` exceeds
    :data:`REST_SETTLED_M_S`, or exceeds :data:`REST_GROWTH_FLOOR_M_S` and ``first``.
    ``settled_s`` is how long into the window its oscillation took to stay below
    :data:`REST_SETTLED_M_S` for good (None: it never did), the price of the rest.
    """
    if not end_s - start_s >= max(REST_MIN_S, min_window_s, 2.0 * span_s):
        return None
    out: dict[str, Any] = {"start_s": start_s, "window_s": end_s - start_s, "span_s": span_s}
    unstable = False
    for name, env in envelopes.items():
        bin_s = float(env.get("bin_s", REST_BIN_S))
        rms = np.asarray(env.get("rms_m_s", []), dtype=float)
        t = (int(env.get("first_bin", 0)) + np.arange(len(rms))) * bin_s
        keep = (t >= start_s) & (t + bin_s <= end_s) & np.isfinite(rms)
        r = rms[keep]
        per = max(1, round(span_s / bin_s))
        if len(r) < 2 * per:
            return None  # this site was not coupled through the window
        first = float(np.sqrt((r[:per] ** 2).mean()))
        last = float(np.sqrt((r[-per:] ** 2).mean()))
        bad = last > REST_SETTLED_M_S or (last > REST_GROWTH_FLOOR_M_S and last > first)
        above = np.flatnonzero(r > REST_SETTLED_M_S)  # the bins still ringing
        settled: float | None = 0.0
        if len(above) and above[-1] == len(r) - 1:
            settled = None
        elif len(above):
            settled = float(t[keep][above[-1] + 1] - start_s)
        out[name] = {
            "first_m_s": first, "last_m_s": last, "settled_s": settled, "unstable": bool(bad)
        }  # fmt: skip
        unstable = unstable or bad
    out["unstable"] = unstable
    return out


def oscillation_index(
    velocity_m_s: np.ndarray, rate_hz: float, cutoff_hz: float = OSCILLATION_CUTOFF_HZ
) -> dict[str, float]:
    """How much an end effector oscillates, from its velocity samples (n, 3) at ``rate_hz``.

    - ``share_above_2hz``: the share of the velocity power (mean removed, all three axes
      summed, periodogram) above :data:`OSCILLATION_CUTOFF_HZ`, in [0, 1]; a smooth
      task motion gives a few per cent, a sustained oscillation most of it.
    - ``envelope_growth``: the RMS of the velocity's part above the cutoff in the last
      quarter of the samples divided by that of the first quarter; > 1 means it grows.

    Both are NaN with fewer than 64 samples. ``cutoff_hz`` replaces the 2 Hz (the keys
    keep their names).
    """
    n = len(velocity_m_s)
    if n < 64:
        return {"share_above_2hz": math.nan, "envelope_growth": math.nan}
    v = velocity_m_s - velocity_m_s.mean(axis=0)
    spectrum = np.fft.rfft(v, axis=0)
    freqs = np.fft.rfftfreq(n, d=1.0 / rate_hz)
    power = (np.abs(spectrum) ** 2).sum(axis=1)
    total = float(power.sum())
    high = freqs > cutoff_hz
    share = float(power[high].sum() / total) if total > 0.0 else 0.0
    spectrum[~high] = 0.0
    hp = np.fft.irfft(spectrum, n=n, axis=0)
    q = n // 4
    first = math.sqrt(float((hp[:q] ** 2).sum(axis=1).mean()))
    last = math.sqrt(float((hp[-q:] ** 2).sum(axis=1).mean()))
    growth = last / first if first > 0.0 else math.nan
    return {"share_above_2hz": share, "envelope_growth": growth}


def stability_object(
    local: dict[str, Any], remote: dict[str, Any], passivity: str
) -> dict[str, Any]:
    """The ``stability`` object of a run's ``summary.json`` from the two site summaries.

    ``oscillation_index`` per site (:func:`stability_of`), ``unstable`` when either site
    is above the threshold (:func:`site_unstable`) or the channel generated more than
    :data:`CHANNEL_ENERGY_MAX_J`; ``energy`` per port (the passivity observers', in every
    mode), and the layer.
    """
    index: dict[str, Any] = {}
    growth: dict[str, Any] = {}
    energy: dict[str, Any] = {}
    unstable = False
    work = 0.0
    for name, s in (("local", local), ("remote", remote)):
        st = s.get("motion", {}).get("stability", {})
        i = st.get("index")
        g = st.get("envelope_growth")
        i = float(i) if isinstance(i, (int, float)) else math.nan
        g = float(g) if isinstance(g, (int, float)) else math.nan
        index[name], growth[name] = i, g
        unstable = unstable or site_unstable(i, g)
        w = s.get("motion", {}).get("coupling_work_j")
        work += float(w) if isinstance(w, (int, float)) else 0.0
        p = s.get("passivity", {})
        if p.get("controller") == "impedance":  # its damper acts beside the coupling wrench
            d = p.get("dissipated_j")
            work -= float(d) if isinstance(d, (int, float)) else 0.0
        rot = p.get("rotation", {})
        if rot.get("controller") == "impedance":  # so does the rotational damper
            d = rot.get("dissipated_j")
            work -= float(d) if isinstance(d, (int, float)) else 0.0
        energy[name] = {k: p.get(k, math.nan) for k in ("in_j", "out_j", "dissipated_j")}
        for k in (
            "max_damping_n_s_per_m", "damping_cap_n_s_per_m", "velocity_floor_m_s",
            "reserve_j", "reserve_min_j", "forgotten_j",
        ):  # fmt: skip
            if k in p:
                energy[name][k] = p[k]
        if "drift" in p:
            energy[name]["drift"] = p["drift"]
        if rot:
            energy[name]["rotation"] = {
                k: rot[k]
                for k in (
                    "in_j", "out_j", "dissipated_j", "max_damping_n_m_s_per_rad",
                    "damping_cap_n_m_s_per_rad", "velocity_floor_rad_s", "reserve_j",
                    "reserve_min_j", "forgotten_j",
                )
                if k in rot
            }  # fmt: skip
    generated = work > CHANNEL_ENERGY_MAX_J
    rest = _rest_of(local, remote)
    if rest is not None:  # the arms were left alone long enough: that decides
        unstable = rest["unstable"]
    return {
        "oscillation_index": index,
        "envelope_growth": growth,
        "rest": rest,
        "verdict": "rest" if rest is not None else "whole run",
        "channel_generated_j": work,
        "unstable": bool(unstable or generated),
        "energy": energy,
        "passivity": passivity,
        "definition": (
            f"rest (when the operator stopped driving early enough for a window of at "
            f"least {REST_MIN_S:g} s and {REST_ROUND_TRIPS:g} round trips, from "
            f"{REST_SKIP_S:g} s plus one round trip after it, to the end): unstable if either "
            f"arm's oscillating velocity (moving average of {REST_TREND_S:g} s or "
            f"{REST_TREND_ROUND_TRIPS:g} round trips removed) over the window's last second "
            f"(or round trip) exceeds {REST_SETTLED_M_S * 1e3:g} mm/s, or "
            f"{REST_GROWTH_FLOOR_M_S * 1e3:g} mm/s and the window's first; otherwise (whole "
            f"run) index: share of the coupled end effector's velocity power above "
            f"{STABILITY_CUTOFF_HZ:g} Hz; unstable: index > {STABILITY_INDEX_MAX:g} at either "
            f"site unless its envelope falls below {STABILITY_DECAY_MAX:g}x (last quarter "
            f"over the first: dying out), or > {0.5 * STABILITY_INDEX_MAX:g} with it growing "
            f"more than {STABILITY_GROWTH_MAX:g}x, or the channel generated more than "
            f"{CHANNEL_ENERGY_MAX_J:g} J (both coupling wrenches' work summed, less what the "
            f"passivity layer's dampers dissipated)"
        ),
    }


def _rest_of(local: dict[str, Any], remote: dict[str, Any]) -> dict[str, Any] | None:
    """The :func:`rest_verdict` of a run, if its operator stopped driving early enough.

    The window starts :data:`REST_SKIP_S` plus the local's round trip (p50) after the
    operator's plan ended (``operator.done_at_s``: the hand let go, or it holds still at its
    last point, a spring to a fixed point) and ends with the shorter site run.
    """
    done = (local.get("operator") or {}).get("done_at_s")
    if not isinstance(done, (int, float)):
        return None
    envs: dict[str, dict[str, Any]] = {}
    ends: list[float] = []
    for name, s in (("local", local), ("remote", remote)):
        env = (s.get("motion") or {}).get("rest_envelope")
        end = s.get("duration_s")
        if not isinstance(env, dict) or not isinstance(end, (int, float)):
            return None
        envs[name] = env
        ends.append(float(end))
    rtt_s = measured_round_trip_s(local) or 0.0
    return rest_verdict(
        envs,
        float(done) + rtt_s + REST_SKIP_S,
        min(ends),
        min_window_s=rest_window_s(rtt_s),
        span_s=max(1.0, rtt_s),
    )


MOTION_SAMPLES_MAX = 1 << 18
"""Velocity samples a site keeps for its stability figures at most (with their times, 8 MB:
43 min at 100 Hz). When the buffer is full, every other sample is dropped and the rate
halves, down to :data:`MOTION_RATE_MIN_HZ`: a session of hours keeps the whole run, at a
lower rate, in constant memory. (Sized by the run's duration alone, a 2 h lockstep soak's
sites grew by 23 MB, 7200 s × 100 Hz × 32 bytes, and an unbounded session stopped keeping
samples after its first hour.)"""
MOTION_RATE_MIN_HZ = 10.0
"""The rate the velocity samples are never thinned below [Hz] (5 Hz Nyquist, above the
oscillation index's 2 Hz cut-off); a run longer than the buffer holds at it keeps its
first part."""


class MotionStats:
    """Per-tick figures of a site's motion and coupling, for experiments.

    While coupled: the coupling wrench f of eq. 2 (its force's peak and RMS [N]) and the
    work it does on the arm, W = Σ (f·v + m·ω) dt [J] (energy the coupling put into this
    arm; the channel generated energy when both sites' W add up to more than zero). Always:
    the end effector's path length [m]. Every ``decimate``-th coupled tick the velocity is
    kept with its time (``capacity`` samples; when full, every other one is dropped and
    ``decimate`` doubles, see :data:`MOTION_SAMPLES_MAX`) for :func:`oscillation_index` and
    :func:`rest_envelope`. The buffer is written through once at the start, so the
    process's memory does not grow with the run. :meth:`add` is a few float operations.

    Args:
        dt_s: Control period [s].
        capacity: Velocity samples kept at most.
        decimate: Keep every N-th coupled tick's velocity (10: 100 Hz at 1 kHz).
    """

    def __init__(self, dt_s: float, capacity: int = 1 << 16, decimate: int = 10) -> None:
        self._dt = dt_s
        self._decimate = decimate
        # written through now (np.full, not np.zeros' lazy pages): no growth or page fault later
        self._velocity = np.full((max(capacity, 2), 3), 0.0)
        self._time = np.full(max(capacity, 2), 0.0)
        self._n_v = 0
        self._coupled_ticks = 0
        self._force_sq_sum = 0.0
        self._force_max = 0.0
        self._work_j = 0.0
        self._path_m = 0.0
        self._prev: list[float] | None = None

    @classmethod
    def for_options(cls, opts: Any) -> MotionStats:
        """Sized for a site's run (its ``duration_s`` and ``rate_hz``), at most
        :data:`MOTION_SAMPLES_MAX` (also when unbounded)."""
        decimate = max(1, round(opts.rate_hz / 100.0))
        if opts.duration_s is None:
            capacity = MOTION_SAMPLES_MAX
        else:
            capacity = min(int(opts.duration_s * opts.rate_hz / decimate) + 1, MOTION_SAMPLES_MAX)
        return cls(1.0 / opts.rate_hz, capacity=capacity, decimate=decimate)

    def add(
        self,
        position_m: Any,
        velocity_m_s: Any,
        omega: Any,
        wrench: Any,
        coupled: bool,
        time_s: float,
    ) -> None:
        """Count one tick at the site's ``time_s`` [s]: end effector position [m], velocity
        [m/s], angular velocity [rad/s], and the wrench [N, N m] acting on the arm while
        ``coupled``."""
        p = position_m.tolist()
        if self._prev is not None:
            dx, dy, dz = p[0] - self._prev[0], p[1] - self._prev[1], p[2] - self._prev[2]
            self._path_m += math.sqrt(dx * dx + dy * dy + dz * dz)
        self._prev = p
        if not coupled:
            return
        fx, fy, fz, mx, my, mz = wrench.tolist()
        vx, vy, vz = velocity_m_s.tolist()
        wx, wy, wz = omega.tolist()
        f2 = fx * fx + fy * fy + fz * fz
        self._force_sq_sum += f2
        if f2 > self._force_max:
            self._force_max = f2
        self._work_j += (fx * vx + fy * vy + fz * vz + mx * wx + my * wy + mz * wz) * self._dt
        if self._coupled_ticks % self._decimate == 0:
            if self._n_v == len(self._velocity):
                self._thin()
            # (after thinning, on the new grid only)
            if self._n_v < len(self._velocity) and self._coupled_ticks % self._decimate == 0:
                self._velocity[self._n_v] = (vx, vy, vz)
                self._time[self._n_v] = time_s
                self._n_v += 1
        self._coupled_ticks += 1

    def _thin(self) -> None:
        """The buffer is full: keep every other sample, at half the rate (see
        :data:`MOTION_SAMPLES_MAX`), unless that falls below :data:`MOTION_RATE_MIN_HZ`."""
        if 1.0 / (self._dt * self._decimate * 2) < MOTION_RATE_MIN_HZ:
            return
        n = self._n_v
        kept = (n + 1) // 2
        self._velocity[:kept] = self._velocity[0:n:2]
        self._time[:kept] = self._time[0:n:2]
        self._n_v = kept
        self._decimate *= 2

    def summary(self, round_trip_s: float | None = None) -> dict[str, Any]:
        """The figures for the site's summary (NaN where nothing was coupled); the rest
        envelope removes the slow motion of :func:`rest_trend_s` at ``round_trip_s`` (the
        site's measured p50; None: no peer answered)."""
        n = self._coupled_ticks
        rate_hz = 1.0 / (self._dt * self._decimate)
        return {
            "path_length_m": self._path_m,
            "coupled_s": n * self._dt,
            "coupling_force_max_n": math.sqrt(self._force_max) if n else math.nan,
            "coupling_force_rms_n": math.sqrt(self._force_sq_sum / n) if n else math.nan,
            "coupling_work_j": self._work_j,
            "oscillation": oscillation_index(self._velocity[: self._n_v], rate_hz),
            "stability": stability_of(self._velocity[: self._n_v], rate_hz),
            "rest_envelope": rest_envelope(
                self._velocity[: self._n_v],
                self._time[: self._n_v],
                rate_hz,
                trend_s=rest_trend_s(round_trip_s),
            ),
        }


class Peaks:
    """Peak coupling force, torque rate and end-effector speed over some of the ticks.

    The site keeps one for the re-engagements (from a hold to 0.5 s after engaged again)
    and one for the fault-free engaged ticks (after a warm-up), so a run compares the two
    (issue 11.5: re-engaging must not yank the operator). The coupling force is the law's
    force without the uncoupled arm's own damping that fades out while engaging (the local
    site's); ``wrench_force_n`` is the law's whole force.
    """

    __slots__ = ("ee_speed_m_per_s", "force_n", "ticks", "torque_rate_nm_per_s", "wrench_force_n")

    def __init__(self) -> None:
        self.force_n = 0.0
        self.wrench_force_n = 0.0
        self.torque_rate_nm_per_s = 0.0
        self.ee_speed_m_per_s = 0.0
        self.ticks = 0

    def add(
        self,
        force_n: float,
        torque_rate_nm_per_s: float,
        ee_speed_m_per_s: float,
        wrench_force_n: float | None = None,
    ) -> None:
        """Count one tick: coupling force [N], torque rate [N m/s], EE speed [m/s], and the
        law's whole force [N] (default: the coupling force)."""
        self.ticks += 1
        if force_n > self.force_n:
            self.force_n = force_n
        w = force_n if wrench_force_n is None else wrench_force_n
        if w > self.wrench_force_n:
            self.wrench_force_n = w
        if torque_rate_nm_per_s > self.torque_rate_nm_per_s:
            self.torque_rate_nm_per_s = torque_rate_nm_per_s
        if ee_speed_m_per_s > self.ee_speed_m_per_s:
            self.ee_speed_m_per_s = ee_speed_m_per_s

    def summary(self) -> dict[str, float]:
        """The peaks as plain data (NaN when no tick was counted)."""
        nan = math.nan
        n = self.ticks
        return {
            "peak_coupling_force_n": self.force_n if n else nan,
            "peak_wrench_force_n": self.wrench_force_n if n else nan,
            "peak_torque_rate_nm_per_s": self.torque_rate_nm_per_s if n else nan,
            "peak_ee_speed_m_per_s": self.ee_speed_m_per_s if n else nan,
            "ticks": n,
        }
