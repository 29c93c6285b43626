r"""Model adequacy of a fit: how large the residual is, and where its power lies.

A fit can give a trustworthy estimate while the model still misses part of the signal (a
contact law, a sensor low-pass, a rod mode the model does not have). The reduced χ² says
*that* the residual exceeds the noise; this module says *where*, so a user can tell a model
error from a wrong basin or a bad noise estimate. For each channel c with residual
:math:`r_i = y^{fit}_{c,i} - y_{c,i}` (fitted − measured, as in the fit's residual), sampled at
:math:`f_s = 1/\Delta t`, and the noise level :math:`\sigma_c` the fit assumed:

1. **Size.** :math:`\mathrm{RMS} = \sqrt{\overline{r^2}}` and :math:`\mathrm{RMS}/\sigma_c`,
   which is ≈ 1 when the model explains the channel to the noise level. The mean
   :math:`\bar r` is reported beside it: a constant offset (an accelerometer bias) is no
   frequency content and is taken out before step 2.
2. **Frequency bands** (:func:`band_shares`). The one-sided periodogram of
   :math:`r - \bar r`,

   .. math:: P_k = \frac{w_k}{n^2}\,\Bigl|\sum_i (r_i - \bar r)\,e^{-2\pi \mathrm{i} ik/n}\Bigr|^2,
             \qquad f_k = \frac{k f_s}{n},\quad k = 0 \dots \lfloor n/2 \rfloor,

   with :math:`w_k = 2` except :math:`w_0 = 1` and (n even) :math:`w_{n/2} = 1`, so that
   :math:`\sum_k P_k = \overline{(r-\bar r)^2}` (Parseval). A band :math:`[f_{lo}, f_{hi})`
   gets the share :math:`\sum_{f_k \in \text{band}} P_k / \sum_k P_k`; the band that ends at
   the Nyquist frequency :math:`f_N = f_s/2` includes it. White noise has a flat spectrum,
   so its expected share is the band's width over :math:`f_N`; the ratio of the two (the
   *excess*) says which band holds more of the misfit than noise would.
3. **Crank-angle segments** (:func:`segment_rms`). The crank angle modulo 360° is cut into
   ``segments`` equal segments (36 of 10° by default; segment k covers
   :math:`[k\,w, (k+1)\,w)`); per segment the residual RMS over the samples in it (all
   revolutions folded together), RMS/σ and the sample count. Impacts and lift-offs happen at
   fixed crank angles, so a contact-law error shows as a few segments with RMS/σ ≫ 1.

:func:`model_adequacy` runs all three for every channel and returns a JSON-serialisable
dict (``model_adequacy`` in ``fit.json``) with a verdict, sentences for a user and a one-line
summary for stderr. The figure is :func:`xh_dae.plotting.adequacy.plot_residuals`.
Everything inside is SI (s, Hz, rad, m/s²); degrees appear only in the outputs.
"""

from __future__ import annotations

import math

import numpy as np

#: default frequency bands [Hz]: the rigid-body motion and gas-force harmonics (< 100 Hz),
#: the first rod modes (100–500 Hz), impact ringing (500–2000 Hz) and what lies above (up to
#: the Nyquist frequency; ``math.inf`` is clipped to it)
DEFAULT_BANDS: tuple[tuple[float, float], ...] = ((0.0, 100.0), (100.0, 500.0), (500.0, 2000.0),
                                                  (2000.0, math.inf))

#: the number of worst segments reported per channel
N_WORST = 3

#: largest relative deviation of a sample interval from the mean interval; the periodogram
#: assumes uniform sampling (the same tolerance as the dataset loader's resampling)
UNIFORM_TOLERANCE = 1e-3

#: a band is named in the messages when its share exceeds the white-noise share by at least
#: this much (an absolute share, 5 percentage points)
MESSAGE_EXCESS = 0.05

#: a segment counts as a notable misfit (named as such in the messages, shaded in the figure)
#: when its RMS/σ reaches this: white noise keeps every segment within a few
#: 1/√(2 n_k) of 1, far below it for the hundreds of samples a 10° segment holds
NOTABLE_SEGMENT_SIGMA = 1.5

#: a residual mean is named in the messages when it carries at least this share of the
#: residual mean square
MESSAGE_MEAN_SHARE = 0.1

# a sample this close below a segment's start edge (in units of the segment width) counts in
# that segment: the radian -> degree round trip of an edge angle (e.g. 10°) lands within
# a few 1e-16 of it, on either side
_EDGE_EPS = 1e-9


def _finite_or_none(x: float):
    """``float(x)`` when finite, else ``None`` (JSON has no NaN)."""
    x = float(x)
    return x if math.isfinite(x) else None


def sample_rate(time) -> float:
    """Sampling rate [Hz] of uniformly spaced sample times ``time`` [s].

    Rule: :math:`f_s = (n-1)/(t_{n-1} - t_0)`, the mean interval's inverse, which is exact
    for a uniform grid and unbiased by round-off in single intervals.

    Raises
    ------
    ValueError
        Fewer than two samples, non-finite or not strictly increasing time, or an interval
        that deviates from the mean by more than :data:`UNIFORM_TOLERANCE` (relative).
    """
    t = np.asarray(time, dtype=float)
    if t.ndim != 1 or t.size < 2:
        raise ValueError(f"time needs at least two samples, got shape {t.shape}")
    if not np.all(np.isfinite(t)):
        raise ValueError("time contains NaN or infinite values")
    dt = np.diff(t)
    if np.any(dt <= 0):
        raise ValueError(f"time is not strictly increasing (first at sample {int(np.argmax(dt <= 0)) + 1})")
    mean = (t[-1] - t[0]) / (t.size - 1)
    dev = float(np.max(np.abs(dt - mean)) / mean)
    if dev > UNIFORM_TOLERANCE:
        raise ValueError(f"time is not uniformly sampled (an interval deviates {100 * dev:.3g} % from the mean; "
                         f"limit {100 * UNIFORM_TOLERANCE:g} %): resample it first (xh_dae.estimation.dataset)")
    return float(1.0 / mean)


def periodogram(residual, fs: float) -> tuple[np.ndarray, np.ndarray]:
    """One-sided periodogram of the mean-removed ``residual`` (module doc, step 2).

    Parameters
    ----------
    residual
        Samples, uniformly spaced, any unit u.
    fs
        Sampling rate [Hz].

    Returns
    -------
    freqs, power
        Frequencies :math:`k f_s/n` [Hz], k = 0 … ⌊n/2⌋, and the power per bin [u²]; the
        powers sum to the variance :math:`\\overline{(r-\\bar r)^2}` (Parseval), so a bin's
        power is its share of the mean square.
    """
    r = np.asarray(residual, dtype=float)
    n = r.size
    x = np.fft.rfft(r - r.mean())
    p = np.abs(x) ** 2 / n ** 2
    # each bin but DC (and, n even, the Nyquist bin) stands for itself and its negative twin
    p[1:] *= 2.0
    if n % 2 == 0:
        p[-1] /= 2.0
    return np.fft.rfftfreq(n, d=1.0 / fs), p


def clip_bands(bands, nyquist: float) -> list[tuple[float, float]]:
    """Bands [Hz] clipped to [0, ``nyquist``]; bands left empty (``lo >= hi``) are dropped.

    Raises
    ------
    ValueError
        A band that is not a pair ``(lo, hi)`` with ``lo < hi`` (``hi`` may be ``math.inf``).
    """
    out = []
    for b in bands:
        try:
            lo, hi = (float(v) for v in b)
        except (TypeError, ValueError):
            raise ValueError(f"a band must be a pair (lo, hi) in Hz, got {b!r}") from None
        if not lo < hi or math.isnan(lo):
            raise ValueError(f"band {b!r}: lo must be < hi (Hz), e.g. (500, 2000)")
        lo, hi = max(lo, 0.0), min(hi, nyquist)
        if lo < hi:
            out.append((lo, hi))
    return out


def band_shares(freqs, power, bands, nyquist: float) -> list[dict]:
    """Share of the residual power per band, against the share of white noise (module doc, step 2).

    Rule: a bin at f belongs to ``[lo, hi)``; a band whose ``hi`` is the Nyquist frequency
    also takes the Nyquist bin, so bands that tile [0, f_N] take every bin once and their
    shares sum to 1. White noise's share is ``(hi - lo) / nyquist`` (flat spectrum).

    Parameters
    ----------
    freqs, power
        From :func:`periodogram`.
    bands
        ``(lo, hi)`` pairs [Hz], already clipped (:func:`clip_bands`).
    nyquist
        f_s / 2 [Hz].

    Returns
    -------
    list of dict
        Per band ``lo_hz``, ``hi_hz``, ``power_share``, ``white_share``, ``excess``
        (power share / white share). The shares are ``None`` when the residual has no power
        (it is constant).
    """
    freqs = np.asarray(freqs, dtype=float)
    power = np.asarray(power, dtype=float)
    total = float(power.sum())
    out = []
    for lo, hi in bands:
        inside = (freqs >= lo) & ((freqs < hi) | ((hi >= nyquist) & (freqs <= nyquist)))
        white = (hi - lo) / nyquist
        share = float(power[inside].sum()) / total if total > 0 else float("nan")
        out.append({"lo_hz": float(lo), "hi_hz": float(hi), "power_share": _finite_or_none(share),
                    "white_share": float(white), "excess": _finite_or_none(share / white)})
    return out


def segment_index(angles_rad, segments: int) -> np.ndarray:
    """Crank-angle segment of each sample: ⌊(θ mod 2π) / (2π/segments)⌋ (module doc, step 3).

    Any real angle is accepted (several revolutions, negative angles): it is reduced modulo
    2π first, so θ and θ + 2πm fall in the same segment.
    """
    a = np.mod(np.asarray(angles_rad, dtype=float), 2.0 * np.pi)
    k = np.floor(a / (2.0 * np.pi / segments) + _EDGE_EPS).astype(int)
    # θ a hair below 2π rounds up to the start of segment 0, where it belongs on the circle
    return np.mod(k, segments)


def segment_rms(residual, angles_rad, sigma: float, segments: int = 36) -> list[dict]:
    """Residual RMS per crank-angle segment, all revolutions folded (module doc, step 3).

    Parameters
    ----------
    residual
        Residual samples [m/s²].
    angles_rad
        Crank angle of each sample [rad], any real value.
    sigma
        Noise standard deviation [m/s²] the fit assumed.
    segments
        Number of equal segments of the revolution.

    Returns
    -------
    list of dict
        Per segment k (in order): ``start_deg`` = k·360/segments, ``end_deg``, ``n`` (samples),
        ``rms_m_s2`` and ``rms_over_sigma`` (``None`` for a segment without samples).
    """
    r = np.asarray(residual, dtype=float)
    k = segment_index(angles_rad, segments)
    count = np.bincount(k, minlength=segments)
    sq = np.bincount(k, weights=r ** 2, minlength=segments)
    width = 360.0 / segments
    out = []
    for j in range(segments):
        rms = math.sqrt(sq[j] / count[j]) if count[j] else float("nan")
        out.append({"start_deg": j * width, "end_deg": (j + 1) * width, "n": int(count[j]),
                    "rms_m_s2": _finite_or_none(rms), "rms_over_sigma": _finite_or_none(rms / sigma)})
    return out


def worst_segments(segs: list[dict], n: int = N_WORST) -> list[dict]:
    """The ``n`` segments with the largest RMS/σ (largest first; empty segments skipped).

    Ties keep crank-angle order (stable sort), so the result is reproducible.
    """
    filled = [s for s in segs if s["rms_over_sigma"] is not None]
    ranked = sorted(filled, key=lambda s: -s["rms_over_sigma"])[:n]
    return [{"start_deg": s["start_deg"], "end_deg": s["end_deg"], "rms_m_s2": s["rms_m_s2"],
             "rms_over_sigma": s["rms_over_sigma"]} for s in ranked]


def _fmt_hz(f: float) -> str:
    return f"{f:.0f}" if f >= 10 else f"{f:.3g}"


def _fmt_deg(a: float) -> str:
    return f"{a:g}"


def _fmt_sigma(x: float) -> str:
    return f"{x:.2f}" if x < 10 else f"{x:.3g}"


def _channel_message(label: str, ch: dict) -> str:
    """One sentence on where a channel's misfit lies (size, band, segment, offset)."""
    parts = [f"residual RMS {ch['rms_m_s2']:.3g} m/s^2 ({_fmt_sigma(ch['rms_over_sigma'])} σ)"]
    bands = [b for b in ch["bands"] if b["power_share"] is not None]
    if bands:
        top = max(bands, key=lambda b: b["power_share"] - b["white_share"])
        if top["power_share"] - top["white_share"] >= MESSAGE_EXCESS:
            parts.append(f"{100 * top['power_share']:.0f} % of the residual power lies in "
                         f"{_fmt_hz(top['lo_hz'])}–{_fmt_hz(top['hi_hz'])} Hz "
                         f"(white noise: {100 * top['white_share']:.0f} %)")
        else:
            parts.append("its power is spread over frequency like white noise")
    if ch["worst_segments"]:
        w = ch["worst_segments"][0]
        where = f"{_fmt_deg(w['start_deg'])}–{_fmt_deg(w['end_deg'])}°"
        if w["rms_over_sigma"] >= NOTABLE_SEGMENT_SIGMA:
            parts.append(f"the largest misfit is at {where} (RMS {_fmt_sigma(w['rms_over_sigma'])} σ)")
        else:
            parts.append(f"no crank-angle segment reaches {NOTABLE_SEGMENT_SIGMA:g} σ "
                         f"(largest: {where}, RMS {_fmt_sigma(w['rms_over_sigma'])} σ)")
    if ch["mean_share"] is not None and ch["mean_share"] >= MESSAGE_MEAN_SHARE:
        parts.append(f"{100 * ch['mean_share']:.0f} % of its mean square is a constant offset of "
                     f"{ch['mean_m_s2']:.3g} m/s^2 (a sensor bias the fit did not remove?)")
    return f"{label}: " + "; ".join(parts)


def summary_line(chi2_reduced: float, chi2_max: float, adequate: bool) -> str:
    """One sentence for stderr: what the χ² verdict means for the user."""
    if adequate:
        return (f"the model explains the data to the noise level: reduced chi^2 {chi2_reduced:.3g} "
                f"<= {chi2_max:.3g}")
    return (f"the model does not explain the data to the noise level: reduced chi^2 {chi2_reduced:.3g} "
            f"> {chi2_max:.3g}; the estimates and intervals account for this model error "
            f"(see model_adequacy in fit.json)")


def model_adequacy(time, angles_rad, measured: dict, fitted: dict, sigma: dict, chi2_reduced: float,
                   chi2_max: float, bands_hz=DEFAULT_BANDS, segments: int = 36) -> dict:
    """How well the fitted model explains the data, and where it does not (module doc).

    Rule: the fit is *adequate* when ``chi2_reduced <= chi2_max`` — the residual is about as
    large as the noise the fit assumed. Whatever the verdict, every channel's residual
    (fitted − measured) is split by frequency band and by crank-angle segment, because the
    location of the misfit says what the model lacks (contact ringing at high frequency near
    the impact angles, a rod mode in one band, an offset at 0 Hz).

    Parameters
    ----------
    time
        Sample times [s], uniformly spaced (shape (n,)).
    angles_rad
        Crank angle of each sample [rad], any real value (taken modulo 2π).
    measured, fitted
        Channel label (e.g. ``"a_y3 [m/s^2]"``) -> samples [m/s²] in time order; every
        measured channel must be in ``fitted`` and in ``sigma``.
    sigma
        Channel label -> noise standard deviation [m/s²] the fit assumed (> 0).
    chi2_reduced, chi2_max
        The fit's reduced χ² and the largest value accepted as explaining the data.
    bands_hz
        ``(lo, hi)`` pairs [Hz]; clipped to the Nyquist frequency, empty ones dropped.
    segments
        Number of equal crank-angle segments of the revolution (36: 10° each).

    Returns
    -------
    dict
        JSON-serialisable (no NaN or infinity: such values are ``None``)::

            chi2_reduced, chi2_max, adequate      the verdict (chi2_max None: no limit)
            n_samples, sample_rate_hz, nyquist_hz, segment_width_deg
            notable_segment_sigma                 RMS/σ from which a segment is called a misfit
            channels: {label: {
                sigma_m_s2, rms_m_s2, rms_over_sigma,
                mean_m_s2, mean_share            residual mean and its share of the mean square
                bands: [{lo_hz, hi_hz, power_share, white_share, excess}, ...]
                segments: [{start_deg, end_deg, n, rms_m_s2, rms_over_sigma}, ...]
                worst_segments: [{start_deg, end_deg, rms_m_s2, rms_over_sigma}, ...]  (3, worst first)
            }}
            messages: [str, ...]                  the verdict, then one sentence per channel
            summary_line: str                     one sentence for stderr

    Raises
    ------
    ValueError
        Non-uniform or non-increasing time, arrays of different lengths, a channel missing
        from ``fitted`` or ``sigma``, a non-positive σ, non-finite samples, ``segments < 1``
        or a malformed band.
    """
    fs = sample_rate(time)
    nyq = fs / 2.0
    n = int(np.asarray(time).size)
    ang = np.asarray(angles_rad, dtype=float)
    if ang.shape != (n,):
        raise ValueError(f"angles_rad has shape {ang.shape}, time has {n} samples")
    if not np.all(np.isfinite(ang)):
        raise ValueError("angles_rad contains NaN or infinite values")
    segments = int(segments)
    if segments < 1:
        raise ValueError(f"segments must be >= 1, got {segments}")
    bands = clip_bands(bands_hz, nyq)
    if not measured:
        raise ValueError("no channels in measured")
    chi2_reduced, chi2_max = float(chi2_reduced), float(chi2_max)
    adequate = bool(chi2_reduced <= chi2_max)

    channels = {}
    for label, y in measured.items():
        if label not in fitted:
            raise ValueError(f"channel {label!r} is measured but not fitted; fitted has {sorted(fitted)}")
        if label not in sigma:
            raise ValueError(f"channel {label!r} has no noise level in sigma; sigma has {sorted(sigma)}")
        s = float(sigma[label])
        if not (s > 0 and math.isfinite(s)):
            raise ValueError(f"sigma[{label!r}] = {s}: must be a positive, finite noise level [m/s^2]")
        y = np.asarray(y, dtype=float)
        f = np.asarray(fitted[label], dtype=float)
        if y.shape != (n,) or f.shape != (n,):
            raise ValueError(f"channel {label!r}: measured {y.shape} and fitted {f.shape} must both have the "
                             f"{n} samples of time")
        r = f - y
        if not np.all(np.isfinite(r)):
            raise ValueError(f"channel {label!r}: the residual contains NaN or infinite values")
        ms = float(np.mean(r ** 2))
        mean = float(np.mean(r))
        freqs, power = periodogram(r, fs)
        segs = segment_rms(r, ang, s, segments)
        channels[label] = {
            "sigma_m_s2": s,
            "rms_m_s2": math.sqrt(ms),
            "rms_over_sigma": math.sqrt(ms) / s,
            "mean_m_s2": mean,
            "mean_share": _finite_or_none(mean ** 2 / ms) if ms > 0 else None,
            "bands": band_shares(freqs, power, bands, nyq),
            "segments": segs,
            "worst_segments": worst_segments(segs),
        }

    messages = [("adequate: " if adequate else "model error: ")
                + summary_line(chi2_reduced, chi2_max, adequate)]
    messages += [_channel_message(label, ch) for label, ch in channels.items()]
    return {
        "chi2_reduced": _finite_or_none(chi2_reduced),
        "chi2_max": _finite_or_none(chi2_max),
        "adequate": adequate,
        "n_samples": n,
        "sample_rate_hz": fs,
        "nyquist_hz": nyq,
        "segment_width_deg": 360.0 / segments,
        "notable_segment_sigma": NOTABLE_SEGMENT_SIGMA,
        "channels": channels,
        "messages": messages,
        "summary_line": summary_line(chi2_reduced, chi2_max, adequate),
    }
