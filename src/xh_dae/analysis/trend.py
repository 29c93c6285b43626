r"""The subsidence trend of a series of fits and the date it reaches a level, with an interval.

Model
-----
The fitted subsidence :math:`y_i` of the record taken at time :math:`t_i` (POSIX seconds) is

.. math::  y_i = a + b\,\tau_i + e_i, \qquad \tau_i = t_i - t_\mathrm{ref}, \qquad
           e_i \sim N(0,\ \varphi\,(\sigma_i^2 + s_b^2)),

linear in time, :math:`t_\mathrm{ref}` the first record's time, :math:`\sigma_i` the fit's standard
error (from its 95 % interval, :math:`\sigma_i = (\mathrm{hi}_i - \mathrm{lo}_i)/(2 \cdot 1.96)`, so
that a widened sandwich interval weighs less), :math:`s_b` a *between-record scatter* common to all
records (the wear's own wander from the line, and the fits' model error, which their intervals do
not hold: under model error they are far too narrow, 0.01–1 % of d), and :math:`\varphi \ge 1` a
variance factor that may widen the intervals, never narrow them. Without :math:`s_b` the weights
:math:`1/\sigma_i^2` of fits with intervals of 0.01 µm and 1 µm would differ ten-thousandfold for
records that are, in fact, about equally good; with it a fit weighs by its own variance where that is
larger than the common scatter.

Estimation (:func:`fit_trend`)
------------------------------
1. Weights :math:`w_i = 1/(\sigma_i^2 + s_b^2)` (first :math:`s_b = 0`); weighted least squares for
   :math:`(a, b)` with weights :math:`w_i h_i` (``numpy.linalg.lstsq`` on scaled time and the rows
   scaled by :math:`\sqrt{w_i h_i}`); residuals :math:`r_i`.
2. :math:`s_b` robustly: the smallest :math:`s_b \ge 0` with
   :math:`1.4826\ \mathrm{median}_i\, |r_i| / \sqrt{\sigma_i^2 + s_b^2} \le 1` (the standardized
   residuals' median absolute deviation is that of a standard normal; ``scipy.optimize.brentq``), so
   that outliers do not inflate it.
3. Robustness by Huber IRLS: standardized residuals :math:`z_i = r_i \sqrt{w_i}`, Huber weights
   :math:`h_i = \min(1, c/|z_i|)`, :math:`c = 1.345` (95 % efficiency for normal errors). Repeat 1–3
   until the weights and :math:`s_b` change by less than 1e-10 (relative). Points with
   :math:`|z_i| > 3` are flagged as outliers. ``robust=False`` keeps every :math:`h_i = 1`.
4. :math:`\hat\varphi = \max\left(1,\ \sum_i w_i h_i r_i^2 / (n - 2)\right)`, covariance of
   :math:`(a, b)`: :math:`V = \hat\varphi\,(X^\top W H X)^{-1}`; intervals use Student's
   :math:`t_{n-2}` 0.975 quantile :math:`q`. Needs :math:`n \ge 3` records.

With every :math:`h_i = 1` and the scatter :math:`s_b` fixed, this is the closed form of a weighted
linear fit: :math:`\Delta = S S_{\tau\tau} - S_\tau^2`, :math:`b = (S S_{\tau y} - S_\tau S_y)/\Delta`,
:math:`a = (S_{\tau\tau} S_y - S_\tau S_{\tau y})/\Delta`, :math:`V_{aa} = \hat\varphi S_{\tau\tau}/\Delta`,
:math:`V_{bb} = \hat\varphi S/\Delta`, :math:`V_{ab} = -\hat\varphi S_\tau/\Delta` with the weighted sums
:math:`S = \sum w_i`, :math:`S_\tau = \sum w_i \tau_i`, ... .

Forecast (:meth:`TrendFit.crossing`)
------------------------------------
The trend reaches a level :math:`L` at :math:`\tau^* = (L - a)/b`. Its 95 % interval is where the
line's 95 % **confidence band** :math:`a + b\tau \pm q\,\mathrm{se}(\tau)`,
:math:`\mathrm{se}^2 = V_{aa} + 2\tau V_{ab} + \tau^2 V_{bb}`, crosses :math:`L` (the inverse-regression
or Fieller interval): the roots of

.. math::  (b^2 - q^2 V_{bb})\,\tau^2 + 2\,((a - L)\,b - q^2 V_{ab})\,\tau + (a - L)^2 - q^2 V_{aa} = 0.

The earlier root is where the band's upper edge reaches the level, the later one where its lower
edge does. The band of the *line* is used, not the prediction band of a new fit, because the level
applies to the subsidence itself; a single fit's scatter about the line is estimation error. The
band crossing, unlike the delta method, is asymmetric as the ratio :math:`(L - a)/b` is, and it says
when the data do not bound the date: if the slope is not significantly different from zero
(:math:`b^2 \le q^2 V_{bb}`) the interval is unbounded.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy.optimize import brentq

#: Huber's tuning constant (95 % efficiency at the normal distribution)
HUBER_C = 1.345
#: standardized residual above which a point is flagged as an outlier
OUTLIER_Z = 3.0
#: 1 / Phi^-1(3/4): the median absolute value of a standard normal sample times this is 1
MAD_TO_SIGMA = 1.482602218505602
#: the normal 0.975 quantile: a fit's 95 % interval is +-1.96 of its standard error
Z95 = 1.959963984540054


def sigma_from_ci95(lo, hi):
    """Standard errors from 95 % intervals, ``(hi - lo) / (2 * 1.96)`` (module doc)."""
    return (np.asarray(hi, dtype=float) - np.asarray(lo, dtype=float)) / (2.0 * Z95)


@dataclass(frozen=True)
class Crossing:
    """When the trend line reaches a level (module doc: Forecast).

    Attributes
    ----------
    level
        The level [m].
    time
        POSIX seconds when the line reaches it; NaN if the line does not rise (``slope <= 0``).
    lo, hi
        The 95 % interval [POSIX s]; ``-inf``/``inf`` for an open end.
    bounded
        The slope is significantly positive, so both ends are finite.
    """

    level: float
    time: float
    lo: float
    hi: float
    bounded: bool


@dataclass(frozen=True)
class TrendFit:
    """A robust weighted linear trend (module doc); times are POSIX seconds, values metres,
    ``between`` the between-record scatter s_b [m], ``phi`` the variance factor."""

    t_ref: float
    intercept: float
    slope: float
    cov: np.ndarray
    phi: float
    phi_raw: float
    quantile: float
    times: np.ndarray
    values: np.ndarray
    sigma: np.ndarray
    robust_weights: np.ndarray
    standardized: np.ndarray
    between: float
    iterations: int

    @property
    def n(self) -> int:
        return int(self.times.size)

    @property
    def dof(self) -> int:
        return self.n - 2

    @property
    def outliers(self) -> np.ndarray:
        """Points with ``|z| > 3`` (module doc)."""
        return np.abs(self.standardized) > OUTLIER_Z

    @property
    def slope_stderr(self) -> float:
        return float(math.sqrt(self.cov[1, 1]))

    def value(self, t):
        """The trend line at POSIX times ``t`` [m]."""
        return self.intercept + self.slope * (np.asarray(t, dtype=float) - self.t_ref)

    def stderr(self, t):
        """Standard error of the line at ``t`` [m]: ``sqrt(Vaa + 2 tau Vab + tau^2 Vbb)``."""
        tau = np.asarray(t, dtype=float) - self.t_ref
        v = self.cov[0, 0] + 2 * tau * self.cov[0, 1] + tau ** 2 * self.cov[1, 1]
        return np.sqrt(np.maximum(v, 0.0))

    def band(self, t):
        """The line's 95 % confidence band at ``t``: ``(lo, hi)`` [m]."""
        v, se = self.value(t), self.stderr(t)
        return v - self.quantile * se, v + self.quantile * se

    def crossing(self, level: float) -> Crossing:
        """When the line reaches ``level`` and the band-crossing interval (module doc)."""
        a, b, q2 = self.intercept, self.slope, self.quantile ** 2
        vaa, vab, vbb = self.cov[0, 0], self.cov[0, 1], self.cov[1, 1]
        if not b > 0:  # a line that does not rise reaches no level above it
            return Crossing(level, math.nan, -math.inf, math.inf, False)
        t_star = self.t_ref + (level - a) / b
        qa = b * b - q2 * vbb
        qb = 2.0 * ((a - level) * b - q2 * vab)
        qc = (a - level) ** 2 - q2 * vaa
        disc = qb * qb - 4.0 * qa * qc
        if qa > 0:  # significant slope: two roots around tau*
            r = math.sqrt(max(disc, 0.0))
            roots = sorted(((-qb - r) / (2 * qa), (-qb + r) / (2 * qa)))
            return Crossing(level, t_star, self.t_ref + roots[0], self.t_ref + roots[1], True)
        if disc < 0 or qa == 0:  # the band holds the level at every time
            return Crossing(level, t_star, -math.inf, math.inf, False)
        # qa < 0: the band holds the level outside the roots; tau* is in one of the two open pieces
        r = math.sqrt(disc)
        r1, r2 = sorted(((-qb - r) / (2 * qa), (-qb + r) / (2 * qa)))
        if t_star - self.t_ref >= r2:
            return Crossing(level, t_star, self.t_ref + r2, math.inf, False)
        return Crossing(level, t_star, -math.inf, self.t_ref + r1, False)


def between_scatter(residuals, sigma) -> float:
    """The between-record scatter s_b of step 2 of the module doc [m] (0 when the fits' own errors
    explain the residuals)."""
    r = np.abs(np.asarray(residuals, dtype=float))
    s2 = np.asarray(sigma, dtype=float) ** 2

    def excess(sb2: float) -> float:
        return MAD_TO_SIGMA * float(np.median(r / np.sqrt(s2 + sb2))) - 1.0

    if excess(0.0) <= 0.0:
        return 0.0
    hi = (MAD_TO_SIGMA * float(r.max())) ** 2  # there every standardized residual is <= 1/1.4826
    return math.sqrt(brentq(excess, 0.0, hi, xtol=1e-30, rtol=1e-13))


def fit_trend(times, values, sigma, *, robust: bool = True, max_iter: int = 200) -> TrendFit:
    """Fit the robust weighted linear trend of the module doc.

    Parameters
    ----------
    times
        Record times, POSIX seconds.
    values
        Fitted subsidence [m].
    sigma
        Their standard errors [m] (> 0; :func:`sigma_from_ci95`).
    robust
        Huber IRLS (default); ``False``: every ``h_i = 1`` (the scatter s_b is still estimated).
    max_iter
        Cap on the iterations.

    Raises
    ------
    ValueError
        Fewer than 3 points, non-finite values, a non-positive standard error, or all times equal.
    """
    from ..estimation.result import t_quantile  # lazy: keeps xh_dae.estimation out of xh-report start-up

    t = np.asarray(times, dtype=float)
    y = np.asarray(values, dtype=float)
    s = np.asarray(sigma, dtype=float)
    if not (t.shape == y.shape == s.shape) or t.ndim != 1:
        raise ValueError("times, values and sigma must be 1-D arrays of one length")
    if t.size < 3:
        raise ValueError(f"a trend needs at least 3 records, got {t.size}")
    if not (np.all(np.isfinite(t)) and np.all(np.isfinite(y)) and np.all(np.isfinite(s))):
        raise ValueError("times, values and standard errors must be finite")
    if np.any(s <= 0):
        raise ValueError("every standard error must be > 0")
    if np.ptp(t) <= 0:
        raise ValueError("all records have the same time: no trend in time")
    t_ref = float(t.min())
    span = float(np.ptp(t))
    u = (t - t_ref) / span  # time scaled to [0, 1]: a well-conditioned design (seconds would square 1e7)
    X = np.column_stack([np.ones_like(u), u])
    h = np.ones_like(y)
    sb = 0.0
    it = 0
    for it in range(1, max_iter + 1):
        w = 1.0 / (s ** 2 + sb ** 2)
        sw = np.sqrt(w * h)
        coef = np.linalg.lstsq(X * sw[:, None], y * sw, rcond=None)[0]
        r = y - X @ coef
        sb_new = between_scatter(r, s)
        z = r / np.sqrt(s ** 2 + sb_new ** 2)
        h_new = np.minimum(1.0, HUBER_C / np.maximum(np.abs(z), 1e-300)) if robust else h
        done = (float(np.max(np.abs(h_new - h))) < 1e-10
                and abs(sb_new - sb) <= 1e-10 * max(sb_new, float(np.min(s))))
        h, sb = h_new, sb_new
        if done:
            break
    w = 1.0 / (s ** 2 + sb ** 2)  # the line, residuals and covariance of the final weights
    sw = np.sqrt(w * h)
    coef = np.linalg.lstsq(X * sw[:, None], y * sw, rcond=None)[0]
    r = y - X @ coef
    z = r * np.sqrt(w)
    dof = t.size - 2
    phi_raw = float(np.sum(w * h * r ** 2) / dof)
    phi = max(1.0, phi_raw)
    to_seconds = np.diag([1.0, 1.0 / span])  # (a, b per span) -> (a, b per second)
    cov = to_seconds @ (phi * np.linalg.inv((X * (w * h)[:, None]).T @ X)) @ to_seconds
    return TrendFit(t_ref, float(coef[0]), float(coef[1]) / span, cov, phi, phi_raw, t_quantile(dof), t, y, s, h, z,
                    sb, it)


#: forecast statuses of a level (:func:`forecast`)
FORECAST_STATUSES = ("exceeded", "reached by the trend", "forecast", "not reached within the horizon", "no trend")


@dataclass(frozen=True)
class Forecast:
    """What a series' trend says about one level.

    Attributes
    ----------
    level_name, level
        ``"alarm"``/``"danger"`` and the level [m].
    status
        ``exceeded`` (the latest estimate is at or above the level), ``reached by the trend`` (the
        line crossed it before the latest record, the latest estimate is below), ``forecast`` (the
        line reaches it within the horizon after the latest record), ``not reached within the
        horizon`` (later, or the line does not rise) or ``no trend`` (fewer than 3 records).
    crossing
        :class:`Crossing` of the line (``None`` without a trend).
    horizon_end
        Latest record time + horizon [POSIX s].
    """

    level_name: str
    level: float
    status: str
    crossing: Crossing | None
    horizon_end: float


def forecast(trend: TrendFit | None, level_name: str, level: float, latest_time: float, latest_value: float,
             horizon: float) -> Forecast:
    """Classify a level for a series (:class:`Forecast`); ``horizon`` [s] after the latest record."""
    end = latest_time + horizon
    c = trend.crossing(level) if trend is not None else None
    if latest_value >= level:
        status = "exceeded"
    elif c is None:
        status = "no trend"
    elif not math.isfinite(c.time) or c.time > end:
        status = "not reached within the horizon"
    elif c.time <= latest_time:
        status = "reached by the trend"
    else:
        status = "forecast"
    return Forecast(level_name, float(level), status, c, end)
