r"""A prescribed, slowly varying crank speed: the drive of ``xh-synth --speed-variation``.

The crank angle is prescribed as

.. math::

    \theta(t) = \bar\omega\, t + F K \bigl(1 - \cos(\bar\omega t / K)\bigr), \qquad
    \dot\theta(t) = \bar\omega \bigl(1 + F \sin(\bar\omega t / K)\bigr),

so the speed swings by :math:`\pm F` (``fraction``) about the mean :math:`\bar\omega` (the
parameter set's ``speed_rpm``, a symbolic parameter of the DAE) with a period of :math:`K` mean
revolutions (``period_revolutions``). Revolution means follow: for K = 6 and F = 2 % the six
revolutions of a period turn about +0.95, +1.9, +0.95, −0.95, −1.9, −0.95 % off the mean. The
profile is smooth (every derivative continuous), starts at θ = 0 with θ̇ = ω̄ (so the DAE's
quasi-static start stays consistent) and is monotone for F < 1. F = 0 is the constant-speed drive
θ = ω̄ t.

One implementation for NumPy and CasADi (:mod:`~xh_dae.backend`): the DAE's drive constraint
``θ(t) − θ`` and the synthetic keyphasor pulses (:meth:`SpeedProfile.crossing_times`, where θ
crosses a given angle + 2πk) use the same expression.
"""

from __future__ import annotations

import hashlib
import math
from dataclasses import dataclass

import numpy as np

from ..backend import ops
from ..errors import UsageError

#: mean revolutions per period of the speed swing (``xh-synth --speed-period``)
DEFAULT_PERIOD_REVOLUTIONS = 6.0


@dataclass(frozen=True)
class SpeedProfile:
    """The prescribed drive of the module doc.

    Attributes
    ----------
    fraction
        Relative amplitude F of the speed swing (0 ≤ F < 0.5).
    period_revolutions
        Period K of the swing in mean revolutions (≥ 1).
    """

    fraction: float
    period_revolutions: float = DEFAULT_PERIOD_REVOLUTIONS

    def __post_init__(self):
        if not 0 <= self.fraction < 0.5:
            raise UsageError(f"--speed-variation {self.fraction} must be in [0, 0.5)",
                             "give the speed swing as a fraction, e.g. 0.02 for +-2 %")
        if not self.period_revolutions >= 1:
            raise UsageError(f"--speed-period {self.period_revolutions} must be >= 1 revolution",
                             f"e.g. --speed-period {DEFAULT_PERIOD_REVOLUTIONS:g}")

    @property
    def name(self) -> str:
        """Short identity for model names and cache keys."""
        return f"drv{self.fraction:.6g}k{self.period_revolutions:.6g}".replace(".", "p")

    def angle(self, t, omega):
        """θ(t) [rad] at time(s) ``t`` [s] for the mean speed ``omega`` [rad/s] (NumPy or CasADi)."""
        m = ops(t, omega)
        w, f, k = omega, self.fraction, self.period_revolutions
        return w * t + f * k * (1.0 - m.cos(w * t / k))

    def speed(self, t, omega):
        """θ̇(t) [rad/s] at time(s) ``t`` [s] for the mean speed ``omega`` [rad/s] (NumPy or CasADi)."""
        m = ops(t, omega)
        w, f, k = omega, self.fraction, self.period_revolutions
        return w * (1.0 + f * m.sin(w * t / k))

    def crossing_times(self, angle: float, t_start: float, t_end: float, omega: float) -> np.ndarray:
        """Times in [t_start, t_end] at which θ(t) = ``angle`` + 2πk (k integer), refined by Newton.

        θ is strictly increasing, so there is one crossing per 2π; each starts from the
        constant-speed guess and converges to round-off in a few Newton steps.
        """
        lo, hi = float(self.angle(t_start, omega)), float(self.angle(t_end, omega))
        k = np.arange(math.ceil((lo - angle) / (2 * math.pi)), math.floor((hi - angle) / (2 * math.pi)) + 1)
        target = angle + 2 * math.pi * k
        t = target / omega
        for _ in range(50):
            step = (self.angle(t, omega) - target) / self.speed(t, omega)
            t = t - step
            if np.all(np.abs(step) <= 1e-15 * max(1.0, abs(t_end))):
                break
        return t[(t >= t_start) & (t <= t_end)]

    def to_dict(self) -> dict:
        """The profile for ``*.truth.json``."""
        return {"fraction": self.fraction, "period_revolutions": self.period_revolutions}


@dataclass(frozen=True)
class SplineDrive:
    r"""A measured crank angle θ(t), a C² cubic spline in absolute (record) time: the fit's drive.

    ``xh-fit --keyphasor`` measures θ at the pulses; between them it is a cubic spline
    (:mod:`~xh_dae.estimation.keyphasor`). Written in the truncated-power form of a C² cubic
    spline with breakpoints :math:`b_j`,

    .. math::

        \theta(t) = p(t - b_0) + \sum_{j \ge 1} e_j\,\max(t - b_j, 0)^3,

    (:math:`p` the cubic of the first piece, :math:`e_j` the jumps of the cubic coefficient), one
    expression for NumPy and CasADi, smooth enough for the DAE's acceleration-level drive
    constraint. The DAE's time is shifted by its ``drive_time`` parameter (record time at DAE
    time 0), so one compiled model serves any warm-up length. Outside the breakpoints the end
    pieces continue (the warm-up before the first pulse).

    Attributes
    ----------
    breakpoints
        :math:`b_0, b_1, \ldots` [s].
    cubic
        Coefficients of :math:`p`, highest power first [rad/s³, rad/s², rad/s, rad].
    jumps
        :math:`e_1, e_2, \ldots` [rad/s³].
    """

    breakpoints: tuple
    cubic: tuple
    jumps: tuple
    absolute_time = True  # the DAE adds its drive_time parameter to t

    @classmethod
    def from_spline(cls, spline, t_start: float, t_end: float) -> SplineDrive:
        """The pieces of a :class:`scipy.interpolate.CubicSpline` that cover [t_start, t_end].

        The angle is reduced by whole revolutions so that θ(t_start) lies in [0, 2π).
        """
        x, c = spline.x, spline.c
        i0 = int(np.clip(np.searchsorted(x, t_start, side="right") - 1, 0, x.size - 2))
        i1 = int(np.clip(np.searchsorted(x, t_end, side="left"), i0 + 1, x.size - 1))
        cubic = [float(v) for v in c[:, i0]]
        turns = math.floor(float(spline(t_start)) / (2 * math.pi))
        cubic[3] -= 2 * math.pi * turns
        jumps = tuple(float(c[0, j] - c[0, j - 1]) for j in range(i0 + 1, i1))
        return cls(tuple(float(v) for v in x[i0:i1]), tuple(cubic), jumps)

    @property
    def name(self) -> str:
        """Identity of the spline's values (model names and cache keys)."""
        h = hashlib.sha256(np.asarray(self.breakpoints + self.cubic + self.jumps, dtype="<f8").tobytes())
        return f"kp{h.hexdigest()[:12]}"

    def angle(self, t, omega=None):
        """θ(t) [rad] at record time(s) ``t`` [s] (NumPy or CasADi; ``omega`` unused)."""
        m = ops(t)
        u = t - self.breakpoints[0]
        a, b, c, d = self.cubic
        out = ((a * u + b) * u + c) * u + d
        for bj, e in zip(self.breakpoints[1:], self.jumps):
            out = out + e * m.fmax(t - bj, 0.0) ** 3
        return out

    def speed(self, t, omega=None):
        """θ̇(t) [rad/s] at record time(s) ``t`` [s] (NumPy or CasADi; ``omega`` unused)."""
        m = ops(t)
        u = t - self.breakpoints[0]
        a, b, c, _ = self.cubic
        out = (3 * a * u + 2 * b) * u + c
        for bj, e in zip(self.breakpoints[1:], self.jumps):
            out = out + 3 * e * m.fmax(t - bj, 0.0) ** 2
        return out

    def to_dict(self) -> dict:
        """What identifies the drive (``fit.json``)."""
        return {"kind": "measured (keyphasor spline)", "pieces": len(self.breakpoints),
                "t_first_breakpoint_s": self.breakpoints[0], "sha": self.name}
