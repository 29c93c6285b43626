r"""Impacts detected in a measured acceleration: envelope above a threshold, onset refined.

An impact of the crosshead on a guide is a short pulse of vertical acceleration (a few degrees of
crank angle wide) on a quiet background (free flight, rod vibration). Detection has two steps:

1. **Events.** The deviation from a slow baseline, :math:`x = a - \operatorname{median}_{w_b}(a)`
   (moving median over :data:`BASELINE_DEG`, wide against a pulse so the pulse does not move it),
   is rectified and spread by a short moving maximum over :data:`ENVELOPE_DEG`: the envelope
   :math:`e = \max_{w_e} |x|`. Every run of samples with :math:`e > T` is one event; runs closer
   than :data:`MERGE_DEG` are merged (the ringing after an impact is not a second impact).
   The threshold is :math:`T = \max(10\,\sigma, 0.05 \max|x|)` unless given: ten times the noise
   (:func:`noise_sigma`, the robust spread of the first differences, which the slow background
   hardly changes) and a twentieth of the record's largest pulse, so that on clean data the rod's
   ringing is not taken for impacts.
2. **Onset.** The impact angle is where the pulse *starts* (the contact start the model reports as
   its impact angle), not its peak, which comes ~1° later. Before the half-height point of the
   pulse's leading edge (the last sample before the peak of :math:`|x|` with :math:`|x|` below half
   of it; a dip of the other sign before the pulse is no part of it), a straight line fitted to the :data:`PRE_DEG` of signal that end
   :data:`GAP_DEG` earlier is the local background :math:`b`; the onset is the first crossing of
   :math:`|a - b| = \max(4\sigma, 0.05\,|a_{peak} - b|)` after that window, linearly interpolated
   between samples, its crank angle interpolated in the samples' crank angles. Four sigma keeps
   noise from starting it early (probability ~6e-5 per sample); 5 % of the pulse keeps a
   background that is not quite straight (rod ringing) from doing so on large pulses.

The angle of an event is its onset; its peak is |a| where |x| is largest in the event, with its angle;
its revolution is the sample's. :func:`nearest_model_impacts` compares them with a model's
impact angles on the circle.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy.ndimage import maximum_filter1d, median_filter

#: moving-median window of the baseline [deg of crank angle]
BASELINE_DEG = 20.0
#: moving-maximum window of the envelope [deg]
ENVELOPE_DEG = 1.0
#: events closer than this are one event [deg]
MERGE_DEG = 3.0
#: background fit window before an event, and its gap to the threshold crossing [deg]
PRE_DEG, GAP_DEG = 3.0, 1.0
#: default threshold: this many noise sigmas, and at least this fraction of the largest pulse
THRESHOLD_SIGMAS, THRESHOLD_FRACTION = 10.0, 0.05
#: onset level: this many noise sigmas, and at least this fraction of the pulse
ONSET_SIGMAS, ONSET_FRACTION = 4.0, 0.05


@dataclass
class DetectedImpacts:
    """Impacts found in one channel (one entry per impact, in time order).

    Attributes
    ----------
    channel
        The channel label.
    angle_deg
        Onset crank angle [deg] in [0, 360).
    time_s
        Onset time [s].
    revolution
        Revolution of the onset sample.
    peak
        |a| at the pulse's peak (largest |x|) [m/s²].
    peak_angle_deg
        Crank angle of that peak [deg] in [0, 360).
    threshold, sigma
        Envelope threshold and noise estimate used [m/s²].
    """

    channel: str
    angle_deg: np.ndarray
    time_s: np.ndarray
    revolution: np.ndarray
    peak: np.ndarray
    peak_angle_deg: np.ndarray
    threshold: float
    sigma: float

    def __len__(self) -> int:
        return int(self.angle_deg.size)


def noise_sigma(a) -> float:
    """Robust noise standard deviation of ``a``: 1.4826 · MAD of its first differences / √2.

    White noise of σ gives differences of σ√2; the smooth background and the few pulse samples
    barely move the median, so this is the noise alone (not the signal's spread).
    """
    d = np.diff(np.asarray(a, dtype=float))
    return float(1.4826 * np.median(np.abs(d - np.median(d))) / math.sqrt(2.0))


def _samples(deg: float, per_deg: float, minimum: int = 1) -> int:
    return max(minimum, int(round(deg * per_deg)))


def detect_impacts(theta, a, time=None, revolution=None, channel: str = "", threshold: float | None = None
                   ) -> DetectedImpacts:
    """Impacts in the acceleration ``a`` (module doc).

    Parameters
    ----------
    theta
        Unwrapped (increasing) crank angle of each sample [rad].
    a
        Acceleration samples [m/s²].
    time
        Sample times [s] (default: the sample index).
    revolution
        Revolution of each sample (default: all 0).
    channel
        Label recorded in the result.
    threshold
        Envelope threshold [m/s²]; default :math:`\\max(10\\sigma, 0.05\\max|x|)`.

    Returns
    -------
    DetectedImpacts
    """
    theta, a = np.asarray(theta, dtype=float), np.asarray(a, dtype=float)
    n = a.size
    time = np.arange(n, dtype=float) if time is None else np.asarray(time, dtype=float)
    revolution = np.zeros(n, dtype=int) if revolution is None else np.asarray(revolution, dtype=int)
    per_deg = (n - 1) / max(math.degrees(theta[-1] - theta[0]), 1e-12)  # samples per degree
    sigma = noise_sigma(a)
    x = a - median_filter(a, size=_samples(BASELINE_DEG, per_deg, 3) | 1, mode="nearest")
    env = maximum_filter1d(np.abs(x), size=_samples(ENVELOPE_DEG, per_deg) | 1, mode="nearest")
    thr = float(threshold) if threshold is not None else max(THRESHOLD_SIGMAS * sigma,
                                                             THRESHOLD_FRACTION * float(np.max(np.abs(x))))
    above = env > thr
    edges = np.diff(above.astype(np.int8), prepend=0, append=0)
    starts, ends = np.nonzero(edges == 1)[0], np.nonzero(edges == -1)[0]  # [start, end)
    merge = _samples(MERGE_DEG, per_deg)
    runs: list[list[int]] = []
    for s, e in zip(starts, ends):
        if runs and s - runs[-1][1] < merge:
            runs[-1][1] = e
        else:
            runs.append([int(s), int(e)])
    pre, gap = _samples(PRE_DEG, per_deg, 3), _samples(GAP_DEG, per_deg, 2)
    idx = np.arange(n, dtype=float)
    out = {k: [] for k in ("pos", "peak", "ipeak")}
    for s, e in runs:
        ip = s + int(np.argmax(np.abs(x[s:e])))  # the pulse's peak
        half, sgn = 0.5 * abs(x[ip]), math.copysign(1.0, x[ip])
        i1 = ip  # the half-height sample of its leading edge (a dip before it is not the pulse)
        while i1 > max(s - merge, 0) and sgn * x[i1 - 1] > half:
            i1 -= 1
        lo, hi = max(0, i1 - gap - pre), max(0, i1 - gap)
        if hi - lo >= 3:
            c = np.polyfit(idx[lo:hi], a[lo:hi], 1)
            base = np.polyval(c, idx[hi:i1 + 1])
            b_peak = float(np.polyval(c, ip))
        else:  # a pulse at the very start of the record: the baseline is the median background
            base = a[hi:i1 + 1] - x[hi:i1 + 1]
            b_peak = float(a[ip] - x[ip])
        level = max(ONSET_SIGMAS * sigma, ONSET_FRACTION * abs(a[ip] - b_peak))
        dev = np.abs(a[hi:i1 + 1] - base) - level
        k = int(np.argmax(dev > 0)) if (dev > 0).any() else dev.size - 1
        if k == 0 or dev[k] <= 0:
            pos = float(hi + k)
        else:  # linear interpolation of the level crossing between samples hi+k-1 and hi+k
            pos = hi + k - 1 + float(-dev[k - 1] / (dev[k] - dev[k - 1]))
        out["pos"].append(pos)
        out["peak"].append(abs(float(a[ip])))  # |a| at the pulse's peak
        out["ipeak"].append(ip)
    pos = np.array(out["pos"], dtype=float)
    on_theta = np.interp(pos, idx, theta)
    ipk = np.array(out["ipeak"], dtype=int)
    return DetectedImpacts(
        channel=channel,
        angle_deg=np.mod(np.degrees(on_theta), 360.0),
        time_s=np.interp(pos, idx, time),
        revolution=revolution[np.clip(np.round(pos).astype(int), 0, n - 1)] if n else np.zeros(0, dtype=int),
        peak=np.array(out["peak"], dtype=float),
        peak_angle_deg=np.mod(np.degrees(theta[ipk]), 360.0) if ipk.size else np.zeros(0),
        threshold=thr, sigma=sigma)


def circular_difference_deg(a, b) -> np.ndarray:
    """a − b on the circle [deg], in (−180, 180]."""
    d = np.mod(np.asarray(a, dtype=float) - np.asarray(b, dtype=float) + 180.0, 360.0) - 180.0
    return np.where(d == -180.0, 180.0, d)


def nearest_model_impacts(angle_deg, model_deg) -> tuple[np.ndarray, np.ndarray]:
    """For each detected angle [deg], the nearest model angle on the circle and detected − model [deg].

    Returns NaNs when the model has no impacts.
    """
    angle_deg = np.asarray(angle_deg, dtype=float)
    model_deg = np.asarray(model_deg, dtype=float)
    if model_deg.size == 0 or angle_deg.size == 0:
        return np.full(angle_deg.shape, np.nan), np.full(angle_deg.shape, np.nan)
    d = circular_difference_deg(angle_deg[:, None], model_deg[None, :])
    j = np.argmin(np.abs(d), axis=1)
    return model_deg[j], d[np.arange(angle_deg.size), j]
