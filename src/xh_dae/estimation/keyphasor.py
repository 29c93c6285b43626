r"""Crank angle and speed of every revolution from a once-per-revolution keyphasor pulse.

A keyphasor (``xh-fit --keyphasor COL``) is a pulse column: each rising edge marks the crank
passing a known angle :math:`\theta_K` (``--keyphasor-angle``, default 0 = head-end dead centre).

1. **Edges** (:func:`rising_edges`). The threshold is mid-range, :math:`(x_{min} + x_{max})/2`.
   Debounce by hysteresis (a Schmitt trigger): an edge counts only once the signal has been below
   mid-range − :data:`HYSTERESIS` × range and then reaches mid-range + :data:`HYSTERESIS` × range,
   so noise on a slow edge gives one edge, not several. The edge's time is where the signal last
   crosses mid-range before that, interpolated linearly between the two samples.
2. **Checks** (:func:`check_pulses`). Fewer than 2 pulses, an interval more than
   :data:`INTERVAL_TOLERANCE` (30 %) shorter than the median interval (an extra or too-close
   pulse) or longer (a missing pulse), or more than that without a pulse at either end of the
   record: :class:`~xh_dae.errors.DataError` (exit code 3) naming the time of the bad pulse.
3. **Crank angle** (:meth:`Keyphasor.crank_angle`). Pulse *k* is at :math:`\theta_K + 2\pi k`
   (unwrapped); θ(t) is the not-a-knot cubic spline through them (:meth:`Keyphasor.spline`: C²,
   its slope the speed, continuous from revolution to revolution; a line for two pulses, a
   parabola for three), continued by its end pieces before the first and after the last pulse.
   It was chosen over a monotone cubic (PCHIP) by measurement: on a ±2 % swing of period 6
   revolutions the spline's largest error between the pulses was 0.23° against PCHIP's 0.47°,
   0.003–0.02° away from the ends. Fitted windows run from pulse to pulse (the samples outside
   the pulses are not fitted). The speed of revolution *k* is :math:`2\pi/(t_{k+1} - t_k)`.

What a fit does with it (:func:`~xh_dae.estimation.fit`): the model is driven by this measured
angle (:meth:`Keyphasor.drive`, a :class:`~xh_dae.physics.drive.SplineDrive` in the DAE's drive
constraint) and simulated at the samples' own times; its ``speed_rpm`` is the window's mean speed.
The cheaper angle domain — every sample at its measured angle on one revolution simulated at the
window's mean speed, which cancels the speed deviations to first order in the least-squares
normal equations — is not enough: the speed changes *within* a revolution, and on a noise-free
±2 % record it left 2.3–8.5 m/s² RMS of the vertical acceleration unexplained (noise σ 1.07 m/s²
at 5 %) where the measured drive leaves 0.3–3 (README, "Keyphasor, varying speed").
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy.interpolate import CubicSpline

from ..errors import DataError
from ..physics.drive import SplineDrive

#: hysteresis of the edge detector, a fraction of the signal's range either side of mid-range
HYSTERESIS = 0.1
#: largest relative deviation of a pulse interval from the median interval
INTERVAL_TOLERANCE = 0.3
TWO_PI = 2.0 * math.pi


def rising_edges(t: np.ndarray, x: np.ndarray, where: str = "the keyphasor") -> np.ndarray:
    """Times [s] of the rising edges of the pulse signal ``x`` at times ``t`` (module doc, step 1).

    Raises
    ------
    DataError
        If the signal is constant (no pulses at all).
    """
    x = np.asarray(x, dtype=float)
    lo_v, hi_v = float(np.min(x)), float(np.max(x))
    span = hi_v - lo_v
    if not span > 0:
        raise DataError(f"{where} is constant ({lo_v:g}): no pulses",
                        "give the column of the once-per-revolution pulse (--keyphasor COL)")
    mid = 0.5 * (lo_v + hi_v)
    state = np.zeros(x.size, dtype=np.int8)
    state[x < mid - HYSTERESIS * span] = -1
    state[x >= mid + HYSTERESIS * span] = 1
    idx = np.flatnonzero(state)
    s = state[idx]
    rise = np.flatnonzero((s[1:] == 1) & (s[:-1] == -1))  # a high sample right after a low one
    times = np.empty(rise.size)
    for n, r in enumerate(rise):
        i0, j = idx[r], idx[r + 1]  # last low sample, first high sample
        below = i0 + int(np.flatnonzero(x[i0:j] < mid)[-1])  # last sample below mid-range
        x0, x1 = x[below], x[below + 1]
        times[n] = t[below] + (mid - x0) / (x1 - x0) * (t[below + 1] - t[below])
    return times


def check_pulses(pulses: np.ndarray, t_first: float, t_last: float, where: str = "the keyphasor") -> None:
    """Missing, extra or too-close pulses (module doc, step 2).

    Raises
    ------
    DataError
        Naming the time of the first bad pulse (or the gap without one).
    """
    hint = ("check that the column is the once-per-revolution keyphasor (one rising edge per revolution), "
            "or fit a window without the bad pulse (--start-revolution, --revolutions)")
    if pulses.size < 2:
        found = "" if not pulses.size else f" (at t = {pulses[0]:.9g} s)"
        raise DataError(f"{where}: {pulses.size} rising edge(s) found{found}; the crank angle needs at least "
                        "2 pulses, one per revolution", hint)
    dt = np.diff(pulses)
    med = float(np.median(dt))
    lo, hi = (1 - INTERVAL_TOLERANCE) * med, (1 + INTERVAL_TOLERANCE) * med
    for k in range(dt.size):
        if dt[k] < lo:
            raise DataError(f"{where}: extra or too-close pulse at t = {pulses[k + 1]:.9g} s, "
                            f"{dt[k]:.6g} s after the one before (median interval {med:.6g} s, "
                            f"{60 / med:.6g} rpm)", hint)
        if dt[k] > hi:
            raise DataError(f"{where}: missing pulse: none between t = {pulses[k]:.9g} s and the pulse at "
                            f"t = {pulses[k + 1]:.9g} s ({dt[k]:.6g} s, median interval {med:.6g} s)", hint)
    if pulses[0] - t_first > hi:
        raise DataError(f"{where}: missing pulse: the first pulse is at t = {pulses[0]:.9g} s, "
                        f"{pulses[0] - t_first:.6g} s after the first sample (median interval {med:.6g} s)", hint)
    if t_last - pulses[-1] > hi:
        raise DataError(f"{where}: missing pulse: none after the pulse at t = {pulses[-1]:.9g} s up to the last "
                        f"sample at t = {t_last:.9g} s (median interval {med:.6g} s)", hint)


@dataclass(frozen=True)
class Keyphasor:
    """Pulses of a keyphasor and the crank angle they define (module doc).

    Attributes
    ----------
    column
        The CSV column read.
    angle
        Crank angle θ_K of a rising edge [rad].
    pulse_times
        Times of the rising edges [s], checked (:func:`check_pulses`).
    """

    column: str
    angle: float
    pulse_times: np.ndarray

    @classmethod
    def from_signal(cls, t, x, angle: float = 0.0, column: str = "keyphasor", source: str = "") -> Keyphasor:
        """Detect and check the pulses of signal ``x`` at times ``t`` [s] (steps 1 and 2)."""
        where = f"{source}: keyphasor column {column!r}" if source else f"keyphasor column {column!r}"
        pulses = rising_edges(t, x, where)
        check_pulses(pulses, float(t[0]), float(t[-1]), where)
        return cls(column, float(angle), pulses)

    @property
    def speeds(self) -> np.ndarray:
        """Mean crank speed of every revolution between two pulses [rad/s]."""
        return TWO_PI / np.diff(self.pulse_times)

    def spline(self):
        """θ(t) through the pulses: a not-a-knot cubic spline (a line for 2 pulses, a parabola for 3)."""
        tp = self.pulse_times
        return CubicSpline(tp, self.angle + TWO_PI * np.arange(tp.size), bc_type="not-a-knot", extrapolate=True)

    def crank_angle(self, t) -> np.ndarray:
        """Unwrapped crank angle [rad] at times ``t`` [s] (step 3)."""
        return self.spline()(np.asarray(t, dtype=float))

    def drive(self, t_start: float, t_end: float):
        """The measured θ(t) over [t_start, t_end] as the DAE's drive (:class:`~xh_dae.physics.drive.SplineDrive`)."""
        return SplineDrive.from_spline(self.spline(), t_start, t_end)

    def to_dict(self, window_speed: float | None = None) -> dict:
        """Pulses and the measured speed per revolution, for ``fit.json``."""
        w = self.speeds
        out = {"column": self.column, "angle_deg": math.degrees(self.angle), "pulses": int(self.pulse_times.size),
               "speed_mean_rpm": float(np.mean(w)) * 30 / math.pi,
               "speed_min_rpm": float(w.min()) * 30 / math.pi, "speed_max_rpm": float(w.max()) * 30 / math.pi,
               "revolutions": [{"pulse_time_s": float(t0), "speed_rpm": float(wk) * 30 / math.pi,
                                "speed_rad_s": float(wk)} for t0, wk in zip(self.pulse_times[:-1], w)]}
        if window_speed is not None:
            out["model_speed_rpm"] = window_speed * 30 / math.pi
            out["model_speed_rad_s"] = window_speed
        return out


def mean_speed(time: np.ndarray, theta: np.ndarray) -> float:
    """Mean crank speed [rad/s] over samples at ``time`` [s] with unwrapped angles ``theta`` [rad]."""
    return float((theta[-1] - theta[0]) / (time[-1] - time[0]))
