r"""The jumps of one DAE run and their derivatives: zeros of the Hermite interpolant of an event signal.

Jump angles
-----------
Both guide models locate their event at a zero of the cubic **Hermite** interpolant of a signal g
and its exact time derivative ġ between two output points
(:func:`xh_dae.numerics.crossings.hermite_zeros`; every zero counts, also two inside one output
step, as two jumps are just before they meet at a fold — without these the jump count would drop
one output step early, and births and deaths located on it would be off by up to ~1e-7 m on a 1°
grid, the two roots of a fold at distance δ being ∝ √δ apart):

``guide="bilateral"`` (the paper's model, y3 = −d held): g = F_n, the guide multiplier; its sign
changes are the jumps, +1 (up-jump) where F_n goes from + to −. Ḟ_n is the derivative of the
output along the DAE, ∂y/∂t + ∂y/∂x ẋ + ∂y/∂z ż with ż = −(∂alg/∂z)⁻¹(∂alg/∂t + ∂alg/∂x ẋ)
(:func:`~xh_dae.analysis.sensitivity.dae_run.output_rate_function`). (``xh-sim`` uses a 4-point
cubic of F_n alone; the two agree to the interpolation error, ~1e-7 rad on a 1° grid.)

``guide="contact"``: g = δ, the penetration of a guide, ġ = ∓ẏ3 (δ_lower = −d − y3,
δ_upper = y3 + d − c, :func:`~xh_dae.physics.contact.penetrations`). The jump angle is the
**lift-off** of each guide-to-guide jump, where the penetration of the guide being left falls
through zero, δ(t_j; k) = 0 (:func:`~xh_dae.analysis.contact_events.contact_events`); +1 for a
lift-off from the lower guide, −1 from the upper.

The derivative (AD)
-------------------
The implicit-function theorem on the interpolant H(t; k) at its root t_j,
dt_j/dk = −(∂H/∂k)/(∂H/∂t), where ∂H/∂k is the same Hermite interpolant of the forward
sensitivities ∂g/∂k, ∂ġ/∂k at the two output times (∂F_n/∂k from the output sensitivities,
∂Ḟ_n/∂k the directional derivative of the rate function along them; ∂δ/∂k = ∓∂y3/∂k + ∂(surface)/∂k).
So the AD is the exact derivative of the angle the FD differences; and because a Hermite
interpolant with exact slopes is C¹ across output points, dt_j/dk does not jump when the root moves
past one (a 4-point cubic of g alone does: that cost 1.5e-3 in the AD/FD check at d = 0).
Then θ_j = ω t_j − 2π(cycles − 1), and

    dθ_j/dk = ω dt_j/dk + t_j ∂ω/∂k.

**How ω's dependence on k is handled**: the FD runs at k ± h use the *same output times* t_m as the
nominal run, so the interpolant's nodes do not depend on k and ∂H/∂k needs only the sensitivities
at fixed times; the speed enters through the last term, which is non-zero only for
k = ``speed_rpm`` (∂ω/∂k = 2π/60 s⁻¹ per rpm; computed by CasADi from
:func:`~xh_dae.physics.kinematics.crank_speed`, so any parameter ω depended on would be handled).
The output window is widened by the phase shift the largest FD step can cause,
2π cycles |∂ω/∂k| h_max/ω, so that the revolution at k ± h is inside it; each jump is kept where
0 ≤ θ_j < 2π at the run's own ω.

The revolution's event sequence (:func:`event_signature`) tells the sweep where a birth/death or
a change of the impact sequence lies between two points.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ...numerics.crossings import hermite_interpolant, hermite_zeros
from ..contact_events import contact_events
from .dae_run import Run

TWO_PI = 2.0 * math.pi


@dataclass
class Events:
    """The jumps of one run and what is needed to differentiate them.

    Attributes
    ----------
    theta
        Jump angles [rad] in [0, 2π) (lift-off angles for the contact guide).
    time
        Their times [s].
    direction
        +1 up-jump, −1 down-jump.
    signal
        Per jump, the signal it is a root of (``"F_n"``, ``"lower"`` or ``"upper"``: the guide left).
    signature
        The event sequence of the revolution (:func:`event_signature`).
    impact
        Contact: angle [rad] of the impact completing each jump (may exceed 2π).
    n_impacts
        Contact: contact starts in the revolution (bounces included).
    """

    theta: np.ndarray
    time: np.ndarray
    direction: np.ndarray
    signal: list
    signature: str
    impact: np.ndarray
    n_impacts: int = 0


def event_signature(symbols) -> str:
    """The cyclic sequence of event symbols as one string, independent of where the revolution starts.

    The lexicographically smallest rotation, so that a sequence that only rotates (a jump moving
    across 0°/360°) keeps its signature.
    """
    s = list(symbols)
    if not s:
        return ""
    return " ".join(min(s[i:] + s[:i] for i in range(len(s))))


#: two crossings of the same kind closer than this [rad] across 0°/360° are one event seen twice
SAME_EVENT_RAD = 1e-6

def _in_revolution(theta, kind, eps: float = 1e-3) -> np.ndarray:
    """Mask of the events that belong to the revolution [0, 2π), each counted once.

    An event within ``eps`` of 0°/360° appears twice in the window — near θ = 0 and near θ = 2π, from
    samples a revolution apart that agree to the integration error — and each copy may fall on either
    side of its boundary (a jump at exactly 0°, as at d = 0, gave two or no jumps). The copies are
    paired (same kind, angles equal modulo 2π within :data:`SAME_EVENT_RAD`) and one of each pair is
    kept, preferably one inside [0, 2π); unpaired events outside [0, 2π) are dropped.
    """
    theta, kind = np.asarray(theta, dtype=float), np.asarray(kind)
    inside = (theta >= 0.0) & (theta < TWO_PI)
    keep = inside & (theta >= eps) & (theta < TWO_PI - eps)
    low = np.nonzero((theta >= -eps) & (theta < eps))[0]
    high = np.nonzero((theta >= TWO_PI - eps) & (theta < TWO_PI + eps))[0]
    paired = set()
    for a in low:
        for b in high:
            if b not in paired and kind[a] == kind[b] and abs(theta[a] + TWO_PI - theta[b]) < SAME_EVENT_RAD:
                keep[a if inside[a] or not inside[b] else b] = True
                paired.update((a, b))
                break
    for i in (*low, *high):
        if i not in paired and inside[i]:
            keep[i] = True
    return keep


def find_events(run: Run, sig: dict, guide: str, params) -> Events:
    """The jumps of ``run`` with 0 ≤ θ < 2π (bilateral: F_n sign changes; contact: lift-offs)."""
    t = run.t
    if guide == "bilateral":
        tc, rising, _ = hermite_zeros(t, *sig["F_n"])
        keep = _in_revolution(run.angle(tc), np.where(rising, -1, 1))
        tc, up = tc[keep], ~rising[keep]
        th = np.mod(run.angle(tc), TWO_PI)
        o = np.argsort(th, kind="stable")
        th, tc, up = th[o], tc[o], up[o]
        direction = np.where(up, 1, -1)
        return Events(th, tc, direction, ["F_n"] * th.size,
                      event_signature("u" if d > 0 else "d" for d in direction), np.full(th.size, np.nan))

    lower, upper = -params["subsidence"], -params["subsidence"] + params["guide_clearance"]
    ev = contact_events(t, run.sol.position("y3"), run.sol.velocity("y3"), lower, upper)
    cross = {g: hermite_zeros(t, *sig[g]) for g in ("lower", "upper")}
    keep = _in_revolution(run.angle(ev.liftoff_times), np.array([1 if g == "lower" else -1 for g in ev.liftoff_guides]))
    times = np.asarray(ev.liftoff_times, dtype=float)[keep]
    guides = [g for g, k in zip(ev.liftoff_guides, keep) if k]
    land = np.asarray(ev.landing_times, dtype=float)[keep]
    symbols, n_imp = [], 0
    for g, letter in (("lower", "L"), ("upper", "U")):
        tc, rising, _ = cross[g]
        a = run.angle(tc)
        inside = _in_revolution(a, np.where(rising, 1, -1))
        a = np.mod(a, TWO_PI)
        symbols += [(float(x), letter + ("+" if r else "-")) for x, r in zip(a[inside], rising[inside])]
        n_imp += int(rising[inside].sum())
    symbols.sort()
    th = np.mod(run.angle(times), TWO_PI)
    o = np.argsort(th, kind="stable")
    return Events(th[o], times[o], np.array([1 if guides[i] == "lower" else -1 for i in o], dtype=int),
                  [guides[i] for i in o],
                  event_signature(s for _, s in symbols), run.angle(land[o]), n_imp)


def wrap(x):
    """Angles [rad] wrapped into [−π, π)."""
    return np.mod(np.asarray(x, dtype=float) + math.pi, TWO_PI) - math.pi


def match_jumps(ev: Events, theta_pred: np.ndarray, other: Events, tol: np.ndarray) -> np.ndarray:
    """For each jump of ``ev``: the angle of the unclaimed jump of ``other`` with the same direction nearest
    its predicted angle (NaN if none is within ``tol``)."""
    out = np.full(ev.theta.size, np.nan)
    free = np.ones(other.theta.size, dtype=bool)
    for j in np.argsort(tol, kind="stable"):
        cand = np.nonzero(free & (other.direction == ev.direction[j]))[0]
        if cand.size == 0:
            continue
        gap = np.abs(wrap(other.theta[cand] - theta_pred[j]))
        c = int(cand[np.argmin(gap)])
        if gap.min() <= tol[j]:
            out[j] = other.theta[c]
            free[c] = False
    return out


def event_derivatives(run: Run, ev: Events, sig: dict, dsig: dict, omega_k: float
                      ) -> tuple[np.ndarray, np.ndarray]:
    """dθ_j/dk of every jump (implicit-function theorem on the Hermite interpolant) and its fold offset.

    Returns
    -------
    (dtheta_dk, offset)
        [rad per unit of k], and the signed distance along k to the nearest fold
        δ ≈ H_t²/(2 H_tt H_k) [unit of k] (±inf where the estimate is not finite).
    """
    ad, off = np.full(ev.theta.size, np.nan), np.full(ev.theta.size, np.inf)
    H = {name: hermite_interpolant(run.t, *sig[name]) for name in set(ev.signal)}
    H_k = {name: hermite_interpolant(run.t, *dsig[name]) for name in set(ev.signal)}
    for j, (x, name) in enumerate(zip(ev.time, ev.signal)):
        hk, ht, htt = float(H_k[name](x)), float(H[name](x, 1)), float(H[name](x, 2))
        dt_dk = -hk / ht
        ad[j] = run.omega * dt_dk + x * omega_k
        with np.errstate(divide="ignore", invalid="ignore"):
            o = ht * ht / (2.0 * htt * hk)
        off[j] = o if np.isfinite(o) else np.inf
    return ad, off
