"""Jump-angle branches over a parameter sweep: continuation, births and deaths (folds).

A *branch* is one jump angle θ_j(k) followed continuously as a parameter k (any numeric
parameter: subsidence, speed, a pressure, ...) is swept. Where the number of jumps per
revolution changes, two neighbouring jumps of opposite direction meet and vanish (a *death*,
seen with k growing) or appear (a *birth*): a fold of the root set of F_n(θ, k) = 0, where

    F_n(θ*, k*) = 0   and   ∂F_n/∂θ (θ*, k*) = 0.                              (fold)

Three steps, each in its own function:

1. :func:`track_branches` follows every jump of a :class:`~xh_dae.analysis.jumps.JumpAngles`
   sweep by continuity. At a reference sweep point (default: the first) the jumps are named
   A, B, C, ... in order of crank angle from 0°; stepping away from it in both directions,
   each live branch is matched to a jump of the same direction by a minimum-cost assignment
   on the circle (cost: distance to the linear prediction θ + (dθ/dk) Δk or to the last angle,
   whichever is smaller, at most ``max_step``). A branch with no match ends; a jump that no
   branch claims starts a new branch with the next free letter. Ids and letters never change.
2. :func:`locate_count_changes` brackets every parameter value where the root count changes,
   by vectorised multisection on the count (each round evaluates ``n_split`` interior values of
   every open bracket in one call), until the bracket is narrower than ``rtol`` relative.
3. :func:`newton_fold` polishes the value on the fold condition by Newton's method on the two
   equations above in the two unknowns (θ, k), with the Jacobian::

       J = [[∂F/∂θ,   ∂F/∂k  ],
            [∂²F/∂θ², ∂²F/∂θ∂k]]

   whose entries — first and second derivatives — come from CasADi's AD of the physics code
   (:func:`fn_second_partials`). At a generic fold ∂F/∂k ≠ 0 and ∂²F/∂θ² ≠ 0, so J is regular
   and convergence quadratic; the result is accepted only if it lies in the count bracket.

:func:`analyse_branches` runs all three for the quasi-static model. The same fold expansion
also gives, at any root, the (signed) distance to the nearest fold along k, used to choose
finite-difference steps (:func:`fold_offset`)::

    F ≈ F_k (k − k*) + ½ F_θθ (θ − θ*)²   ⇒   k* − k ≈ F_θ² / (2 F_θθ F_k).

The module is longer than most (~770 lines) because the three steps share their data — the
branches of step 1 say where steps 2 and 3 look, and the events name the branches they end —
and read best as one algorithm; each step is one public function.
"""

from __future__ import annotations

import itertools
import logging
import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field

import numpy as np
from scipy.optimize import linear_sum_assignment

from .jumps import JumpAngles, fn_partials, jump_angles

log = logging.getLogger(__name__)

TWO_PI = 2.0 * math.pi

#: default largest jump-angle change [rad] accepted between neighbouring sweep points
DEFAULT_MAX_STEP = math.radians(15.0)


def wrap_angle(x):
    """Angle (difference) wrapped to [−π, π) [rad]."""
    return np.mod(np.asarray(x, dtype=float) + math.pi, TWO_PI) - math.pi


def branch_letters(n: int, used: Sequence[str] = ()) -> list[str]:
    """The first ``n`` names A, B, ..., Z, AA, AB, ... that are not in ``used``."""
    out, i, taken = [], 0, set(used)
    while len(out) < n:
        j, name = i, ""
        while True:
            name = chr(ord("A") + j % 26) + name
            j = j // 26 - 1
            if j < 0:
                break
        if name not in taken:
            out.append(name)
        i += 1
    return out


# ---------------------------------------------------------------------------- derivatives
def fn_second_partials(theta, p, param: str = "subsidence", values=None) -> dict:
    """F_n and its first and second partial derivatives in (θ, k) by CasADi AD, vectorised.

    Parameters
    ----------
    theta
        Crank angles [rad] (1-D).
    p
        Parameter mapping.
    param
        The parameter k.
    values
        k for each angle (default ``p[param]``).

    Returns
    -------
    dict
        ``F`` [N], ``F_t`` = ∂F_n/∂θ [N/rad], ``F_k`` = ∂F_n/∂k, ``F_tt`` = ∂²F_n/∂θ²,
        ``F_tk`` = ∂²F_n/∂θ∂k — 1-D arrays like ``theta``.
    """
    names = ("F", "F_t", "F_k", "F_tt", "F_tk")
    return dict(zip(names, fn_partials(theta, p, param, values, second=True)))


def fold_offset(theta, p, param: str = "subsidence", values=None, partials: dict | None = None) -> np.ndarray:
    """Signed distance k* − k along the parameter from a root to the nearest fold (estimate).

    From the normal form of a fold, F ≈ F_k (k − k*) + ½ F_θθ (θ − θ*)², evaluated at a root
    (θ, k) of F: k* − k ≈ F_θ² / (2 F_θθ F_k). Exact to leading order near a fold; far from
    one it is only a length scale of the curvature of θ(k) (used to size FD steps).

    Parameters
    ----------
    theta, p, param, values
        As for :func:`fn_second_partials` (``theta`` should be roots of F_n).
    partials
        The result of :func:`fn_second_partials` if already known.

    Returns
    -------
    ndarray
        k* − k in the unit of ``param``; ±inf where F_θθ F_k = 0.
    """
    d = partials if partials is not None else fn_second_partials(theta, p, param, values)
    with np.errstate(divide="ignore", invalid="ignore"):
        off = d["F_t"] ** 2 / (2.0 * d["F_tt"] * d["F_k"])
    return np.where(np.isfinite(off), off, np.inf)


# ---------------------------------------------------------------------------- tracking
@dataclass
class Branch:
    """One jump followed over a sweep (a line θ_j(k)).

    Attributes
    ----------
    id
        Stable integer id (0, 1, ...: the reference jumps first, then births in order found).
    letter
        Name of the branch (A, B, ...).
    direction
        +1 up-jump (F_n from + to −), −1 down-jump.
    k
        Indices into the sweep values where the branch exists (increasing).
    jump
        For each entry of ``k``, the index of the jump in the flat arrays of the
        :class:`~xh_dae.analysis.jumps.JumpAngles` it was tracked in.
    theta
        Jump angle [rad], unwrapped along the branch (a branch crossing 0°/360° stays one
        continuous line and may leave [0, 2π) a little).
    dtheta_dk
        dθ/dk [rad per unit of the parameter] along the branch (implicit-function theorem).
    """

    id: int
    letter: str
    direction: int
    k: np.ndarray
    jump: np.ndarray
    theta: np.ndarray
    dtheta_dk: np.ndarray

    @property
    def first(self) -> int:
        """Index of the first sweep value on the branch."""
        return int(self.k[0])

    @property
    def last(self) -> int:
        """Index of the last sweep value on the branch."""
        return int(self.k[-1])

    def at(self, k: int) -> int | None:
        """Position in ``self.k`` of sweep index ``k``, or ``None`` if the branch is absent there."""
        i = int(np.searchsorted(self.k, k))
        return i if i < self.k.size and self.k[i] == k else None


def _assign(cost: np.ndarray, max_cost: float) -> list[tuple[int, int]]:
    """Minimum-cost matching of rows to columns, pairs with cost > ``max_cost`` dropped.

    Brute force over permutations for up to 4 rows/columns (a revolution rarely has more jumps
    of one direction), else :func:`scipy.optimize.linear_sum_assignment`.
    """
    n_r, n_c = cost.shape
    if n_r == 0 or n_c == 0:
        return []
    big = np.where(cost > max_cost, 1e6 + cost, cost)
    if n_r == n_c == 1:
        pairs = [(0, 0)]
    elif max(n_r, n_c) <= 4:
        best, pairs = math.inf, []
        if n_r <= n_c:
            for cols in itertools.permutations(range(n_c), n_r):
                c = sum(big[r, cc] for r, cc in enumerate(cols))
                if c < best:
                    best, pairs = c, list(enumerate(cols))
        else:
            for rows in itertools.permutations(range(n_r), n_c):
                c = sum(big[rr, cc] for cc, rr in enumerate(rows))
                if c < best:
                    best, pairs = c, [(rr, cc) for cc, rr in enumerate(rows)]
    else:
        r, c = linear_sum_assignment(big)
        pairs = list(zip(r.tolist(), c.tolist()))
    return [(r, c) for r, c in pairs if cost[r, c] <= max_cost]


def track_branches(jumps: JumpAngles, ref: int = 0, max_step: float = DEFAULT_MAX_STEP,
                   letters: Sequence[str] | None = None, valid: np.ndarray | None = None) -> list[Branch]:
    """Follow every jump of a sweep by continuity (module doc, step 1).

    Parameters
    ----------
    jumps
        Jump angles over the sweep; ``jumps.values`` must be sorted (either way).
    ref
        Index of the sweep point whose jumps are named first (default: the first point).
    max_step
        Largest change of a jump angle [rad] accepted between neighbouring (valid) sweep
        points, measured from the linear prediction or from the last angle.
    letters
        Names of the jumps at ``ref`` in order of angle (default A, B, C, ...); used to carry
        names over from another sweep (2-D maps). Later births take the next unused letters.
    valid
        Boolean mask of sweep points to use (failed points are skipped: a branch continues
        across them).

    Returns
    -------
    list of Branch
        In id order: the jumps at ``ref`` (by angle), then the branches born elsewhere.
    """
    n_k = len(jumps.values)
    valid = np.ones(n_k, dtype=bool) if valid is None else np.asarray(valid, dtype=bool)
    if not valid[ref]:
        raise ValueError(f"track_branches: the reference sweep point {ref} is not valid")
    starts = np.searchsorted(jumps.index, np.arange(n_k + 1))
    vals = np.asarray(jumps.values, dtype=float)

    def at(k):
        sl = slice(starts[k], starts[k + 1])
        return np.arange(starts[k], starts[k + 1]), jumps.theta[sl], jumps.direction[sl], jumps.dtheta_dk[sl]

    pts: dict[int, dict[int, tuple[int, float, float]]] = {}  # id -> {k: (jump index, θ unwrapped, dθ/dk)}
    dirs: dict[int, int] = {}
    ji, th0, d0, s0 = at(ref)
    for b in range(th0.size):
        pts[b] = {ref: (int(ji[b]), float(th0[b]), float(s0[b]))}
        dirs[b] = int(d0[b])
    names = list(letters) if letters is not None else branch_letters(th0.size)
    if len(names) != th0.size:
        raise ValueError(f"track_branches: {len(names)} letters for {th0.size} jumps at the reference point")
    next_id = th0.size

    for steps in (range(ref + 1, n_k), range(ref - 1, -1, -1)):
        alive = {b: ref for b in list(pts) if ref in pts[b]}
        for k in steps:
            if not valid[k]:
                continue
            ji, th, dr, sens = at(k)
            free = np.ones(th.size, dtype=bool)
            for direction in (1, -1):
                live = sorted(b for b in alive if dirs[b] == direction)
                cand = np.nonzero(dr == direction)[0]
                if not live or cand.size == 0:
                    continue
                last = np.array([pts[b][alive[b]][1:] for b in live])  # (θ unwrapped, dθ/dk) per live branch
                dk = vals[k] - vals[[alive[b] for b in live]]
                step = last[:, 1] * dk
                pred = last[:, 0] + np.where(np.isfinite(step), step, 0.0)
                tc = th[cand][None, :]
                cost = np.minimum(np.abs(wrap_angle(tc - pred[:, None])), np.abs(wrap_angle(tc - last[:, :1])))
                for r, c in _assign(cost, max_step):
                    b, i = live[r], int(cand[c])
                    t_last = pts[b][alive[b]][1]
                    pts[b][k] = (int(ji[i]), t_last + float(wrap_angle(th[i] - t_last)), float(sens[i]))
                    alive[b] = k
                    free[i] = False
            for b in [b for b, kl in alive.items() if kl != k]:
                del alive[b]  # no match at k: the branch ended (a fold) between kl and k
            for i in np.nonzero(free)[0]:
                pts[next_id] = {k: (int(ji[i]), float(th[i]), float(sens[i]))}
                dirs[next_id] = int(dr[i])
                alive[next_id] = k
                next_id += 1
    names += branch_letters(next_id - len(names), used=names)
    out = []
    for b in range(next_id):
        ks = np.array(sorted(pts[b]), dtype=int)
        rec = [pts[b][k] for k in ks]
        out.append(Branch(b, names[b], dirs[b], ks, np.array([r[0] for r in rec], dtype=int),
                          np.array([r[1] for r in rec]), np.array([r[2] for r in rec])))
    return out


def branch_of_jump(branches: Sequence[Branch], n_jumps: int) -> np.ndarray:
    """For each flat jump index, the position in ``branches`` of its branch (−1 if none)."""
    out = np.full(n_jumps, -1, dtype=int)
    for i, br in enumerate(branches):
        out[br.jump] = i
    return out


# ---------------------------------------------------------------------------- births / deaths
@dataclass
class CountBracket:
    """A bracket [lo, hi] of the parameter in which the jump count changes from ``c_lo`` to ``c_hi``."""

    lo: float
    hi: float
    c_lo: int
    c_hi: int
    interval: int
    upper: int = -1
    complete: bool = True
    merged: int = 1

    def __post_init__(self):
        if self.upper < 0:
            self.upper = self.interval + 1


def _tol(lo: float, hi: float, rtol: float, floor: float) -> float:
    return rtol * max(abs(lo), abs(hi), floor)


def locate_count_changes(count_fn: Callable[[np.ndarray], np.ndarray], values, counts, rtol: float = 1e-10,
                         n_split: int = 32, max_rounds: int = 40, extra: Sequence[int] = (),
                         scale: float | None = None, index=None,
                         guess: Callable[[CountBracket], float | None] | None = None) -> list[CountBracket]:
    """Bracket every parameter value where the root count changes, by vectorised multisection.

    Each round evaluates ``count_fn`` at ``n_split`` evenly spaced interior values of every open
    bracket — all brackets in one call — and keeps each sub-interval whose end counts differ
    (so two changes inside one sweep interval are both found if ``n_split`` resolves them). A
    bracket is closed when narrower than ``rtol · max(|lo|, |hi|, scale)``; each round shrinks
    it by a factor ``n_split + 1`` (bisection is ``n_split = 1``).

    With a ``guess`` (e.g. the fold from :func:`newton_fold`), the first round of a bracket
    evaluates the count only at g ∓ ¼ ``rtol`` |g| instead: if the count changes between these
    two values and nowhere else, the bracket is closed after one call; otherwise multisection
    continues on whatever sub-intervals hold a change. The result is decided by the root counts
    either way — the guess only saves rounds.

    Parameters
    ----------
    count_fn
        ``values (1-D) -> counts`` (integer array; a negative count marks a failed evaluation,
        which stops the refinement of that bracket).
    values, counts
        The sorted sweep values and their jump counts.
    rtol
        Relative width of the final brackets.
    n_split
        Interior points per bracket and round.
    extra
        Indices ``i`` of sweep intervals [values[i], values[i+1]] to search even though their
        end counts agree (a death and a birth in one interval, seen by branch tracking).
    scale
        Floor of the magnitude in the relative width (default: 1e-3 times the span of ``values``),
        so that a change at k = 0 is located to ``rtol · scale``.
    index
        Sweep index of each entry of ``values`` (default ``0, 1, ...``), for sweeps whose failed
        points were left out: :attr:`CountBracket.interval`/``upper`` are these indices, and
        ``extra`` refers to positions in ``values``.

    Returns
    -------
    list of CountBracket
        Sorted by value; ``complete`` is false if refinement stopped early (failed point,
        ``max_rounds``).
    """
    vals = np.asarray(values, dtype=float)
    counts = np.asarray(counts, dtype=int)
    floor = float(scale) if scale is not None else 1e-3 * float(np.ptp(vals)) if vals.size > 1 else 1.0
    index = np.arange(vals.size) if index is None else np.asarray(index, dtype=int)
    todo = sorted(set(np.nonzero(counts[:-1] != counts[1:])[0].tolist()) | set(int(i) for i in extra))
    open_ = [CountBracket(float(vals[i]), float(vals[i + 1]), int(counts[i]), int(counts[i + 1]),
                          int(index[i]), int(index[i + 1]))
             for i in todo if counts[i] >= 0 and counts[i + 1] >= 0]
    done: list[CountBracket] = []
    u = np.arange(1, n_split + 1) / (n_split + 1)
    first = {id(b): (guess(b) if guess is not None else None) for b in open_}

    def split_points(b):
        g = first.pop(id(b), None)
        if g is not None and math.isfinite(g):
            w = 0.25 * _tol(g, g, rtol, floor)  # bracket of half the requested width (clear of rounding)
            if b.lo < g - w and g + w < b.hi:
                return np.array([g - w, g + w])
        return b.lo + (b.hi - b.lo) * u

    for _ in range(max_rounds):
        still = []
        for b in open_:
            if b.hi - b.lo <= _tol(b.lo, b.hi, rtol, floor):
                done.append(b)
            else:
                still.append(b)
        open_ = still
        if not open_:
            break
        xb_all = [split_points(b) for b in open_]
        c_all = np.asarray(count_fn(np.concatenate(xb_all)), dtype=int)
        ends = np.cumsum([x.size for x in xb_all])
        nxt = []
        for b, xb, cb in zip(open_, xb_all, np.split(c_all, ends[:-1])):
            xs = np.concatenate([[b.lo], xb, [b.hi]])
            cs = np.concatenate([[b.c_lo], cb, [b.c_hi]])
            if (cs < 0).any():
                b.complete = False
                done.append(b)
                continue
            for j in np.nonzero(cs[:-1] != cs[1:])[0]:
                nxt.append(CountBracket(float(xs[j]), float(xs[j + 1]), int(cs[j]), int(cs[j + 1]),
                                        b.interval, b.upper))
        open_ = nxt
    for b in open_:
        b.complete = False
        done.append(b)
    return sorted(done, key=lambda b: b.lo)


def merge_noisy_brackets(brackets: Sequence[CountBracket], rtol: float = 1e-6, scale: float = 0.0
                         ) -> list[CountBracket]:
    """Merge count brackets of one sweep interval that lie within ``rtol`` of each other.

    For a model whose root count comes from a numerical integration (the DAE), the count right at
    a fold flickers with the integration error (F_n's extremum is then smaller than its error), and
    multisection returns a cluster of alternating brackets 4 → 2 → 4 → 2 a few 1e-10 apart. Each
    cluster is one change: it becomes one bracket from the first ``lo`` to the last ``hi``, with the
    counts at its ends (its width is the noise band). A cluster whose end counts agree is dropped.

    Parameters
    ----------
    brackets
        From :func:`locate_count_changes` (sorted by value).
    rtol
        Brackets closer than ``rtol · max(|value|, scale)`` are one cluster.
    scale
        Floor of the magnitude (as in :func:`locate_count_changes`).
    """
    out: list[CountBracket] = []
    group: list[CountBracket] = []

    def flush():
        if not group:
            return
        a, b = group[0], group[-1]
        if a.c_lo != b.c_hi or len(group) == 1:
            out.append(CountBracket(a.lo, b.hi, a.c_lo, b.c_hi, a.interval, a.upper,
                                    all(g.complete for g in group), sum(g.merged for g in group)))
        group.clear()

    for b in sorted(brackets, key=lambda x: x.lo):
        if group and b.interval == group[-1].interval and \
                b.lo - group[-1].hi <= rtol * max(abs(b.lo), abs(group[-1].hi), scale):
            group.append(b)
            continue
        flush()
        group.append(b)
    flush()
    return out


def newton_fold(p, param: str, theta0, k0, max_iter: int = 30, ktol: float = 1e-15,
                ttol: float = 1e-13) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Solve the fold condition F_n = ∂F_n/∂θ = 0 for (θ, k) by Newton's method, vectorised.

    Parameters
    ----------
    p
        Parameter mapping (``param`` is replaced by the unknown k).
    param
        The parameter k.
    theta0, k0
        Starting points [rad], [unit of ``param``] (1-D, equal length).
    max_iter
        Newton iterations at most.
    ktol, ttol
        Converged when |Δk| ≤ ``ktol`` · max(|k|, 1e-300) and |Δθ| ≤ ``ttol``.

    Returns
    -------
    theta, k, converged, residual
        Fold angle [rad] (wrapped to [0, 2π)), parameter value, convergence flags, and
        max(|F_n| / scale, |∂F_n/∂θ| / scale) at the result with scale = |∂F_n/∂k|·|k| +
        |∂²F_n/∂θ²| (dimensionless).
    """
    th = np.atleast_1d(np.asarray(theta0, dtype=float)).copy()
    k = np.atleast_1d(np.asarray(k0, dtype=float)).copy()
    conv = np.zeros(th.size, dtype=bool)
    for _ in range(max_iter):
        d = fn_second_partials(th, p, param, k)
        a, b, c, e = d["F_t"], d["F_k"], d["F_tt"], d["F_tk"]
        det = a * e - b * c
        with np.errstate(divide="ignore", invalid="ignore"):
            dth = -(e * d["F"] - b * d["F_t"]) / det
            dk = -(a * d["F_t"] - c * d["F"]) / det
        ok = np.isfinite(dth) & np.isfinite(dk)
        dth, dk = np.where(ok, dth, 0.0), np.where(ok, dk, 0.0)
        th, k = th + np.where(conv, 0.0, dth), k + np.where(conv, 0.0, dk)
        conv |= ok & (np.abs(dk) <= ktol * np.maximum(np.abs(k), 1e-300)) & (np.abs(dth) <= ttol)
        if conv.all():
            break
    d = fn_second_partials(th, p, param, k)
    scale = np.abs(d["F_k"]) * np.maximum(np.abs(k), 1e-300) + np.abs(d["F_tt"])
    with np.errstate(divide="ignore", invalid="ignore"):
        res = np.maximum(np.abs(d["F"]), np.abs(d["F_t"])) / scale
    return np.mod(th, TWO_PI), k, conv & np.isfinite(res), res


@dataclass
class BranchEvent:
    """A parameter value where branches are born or die (the jump count changes).

    Attributes
    ----------
    kind
        ``"death"`` if the count drops as the parameter grows, ``"birth"`` if it rises.
    value
        Parameter value [unit of the parameter]: the fold of :func:`newton_fold` if it converged
        inside the count bracket, else the bracket's midpoint.
    theta
        Crank angle [rad] where the two jumps meet (the fold angle, or the midpoint of the closest
        pair of opposite jumps at the bracket end with more jumps).
    branches
        Letters of the branches that end (death) or start (birth) there.
    count_below, count_above
        Jumps per revolution just below and just above ``value``.
    bracket
        (lo, hi) from multisection on the root count.
    method
        ``"fold Newton"`` or ``"bisection"``.
    fold_residual
        Dimensionless residual of the fold equations (:func:`newton_fold`), NaN for bisection.
    complete
        False if the bracket could not be refined to the requested width.
    """

    kind: str
    value: float
    theta: float
    branches: tuple
    count_below: int
    count_above: int
    bracket: tuple
    method: str
    fold_residual: float = math.nan
    complete: bool = True
    extra: dict = field(default_factory=dict)

    @property
    def rel_width(self) -> float:
        """Width of the count bracket relative to |value|."""
        lo, hi = self.bracket
        return (hi - lo) / max(abs(self.value), 1e-300)

    def to_dict(self) -> dict:
        """Plain dict (angles also in degrees) for JSON and tables."""
        return {"kind": self.kind, "value": self.value, "angle_deg": math.degrees(self.theta),
                "branches": list(self.branches), "count_below": self.count_below,
                "count_above": self.count_above, "bracket": list(self.bracket),
                "bracket_rel_width": self.rel_width, "method": self.method,
                "fold_residual": self.fold_residual, "complete": self.complete}


def _closest_pair(theta: np.ndarray, direction: np.ndarray) -> float | None:
    """Midpoint [rad] of the closest neighbouring jumps (on the circle) of opposite direction."""
    if theta.size < 2:
        return None
    o = np.argsort(theta)
    t, d = theta[o], direction[o]
    gap = np.mod(np.roll(t, -1) - t, TWO_PI)
    gap = np.where(d != np.roll(d, -1), gap, np.inf)
    i = int(np.argmin(gap))
    if not np.isfinite(gap[i]):
        return None
    return float(np.mod(t[i] + 0.5 * gap[i], TWO_PI))


def classify_events(brackets: Sequence[CountBracket], branches: Sequence[Branch], values,
                    fold: Callable | None = None, pair_angle: Callable | None = None) -> list[BranchEvent]:
    """Turn count brackets into :class:`BranchEvent` s: refine on the fold, name the branches.

    Parameters
    ----------
    brackets
        From :func:`locate_count_changes`.
    branches
        From :func:`track_branches` over the same sweep (names the branches involved).
    values
        The sweep values.
    fold
        ``fold(theta0, k0) -> (theta, k, converged, residual)`` (e.g. :func:`newton_fold` bound to a
        model), or ``None`` for bisection only.
    pair_angle
        ``pair_angle(bracket) -> θ`` [rad]: the midpoint of the closest opposite pair of jumps at
        the bracket's end with more jumps (a starting angle for ``fold``), or ``None``
        (:func:`sweep_pair_angle`).
    """
    vals = np.asarray(values, dtype=float)
    events = []
    for b in brackets:
        death = b.c_hi < b.c_lo
        mid = 0.5 * (b.lo + b.hi)
        theta = pair_angle(b) if pair_angle is not None else None
        value, method, res = mid, "bisection", math.nan
        if fold is not None and theta is not None:
            t_f, k_f, conv, r = fold(np.array([theta]), np.array([mid]))
            w = b.hi - b.lo
            if conv[0] and b.lo - w <= k_f[0] <= b.hi + w:
                value, theta, method, res = float(k_f[0]), float(t_f[0]), "fold Newton", float(r[0])
            else:
                log.debug("fold Newton from (%.6g rad, %.12g) did not converge into the bracket", theta, mid)
        if death:
            side = b.interval
            cand = [br for br in branches if br.last == side and b.upper < vals.size]
        else:
            side = b.upper
            cand = [br for br in branches if br.first == side]
        n = abs(b.c_lo - b.c_hi)
        if theta is not None and cand:
            cand.sort(key=lambda br: abs(float(wrap_angle(br.theta[br.at(side)] - theta))))
        names = tuple(sorted(br.letter for br in cand[:n]))
        if theta is None and cand:
            theta = float(np.mod(np.mean([br.theta[br.at(side)] for br in cand[:n]]), TWO_PI))
        events.append(BranchEvent("death" if death else "birth", value,
                                  math.nan if theta is None else float(theta), names,
                                  b.c_lo, b.c_hi, (b.lo, b.hi), method, res, b.complete))
    return events


def flagged_intervals(branches: Sequence[Branch], counts, valid=None) -> list[int]:
    """Intervals between neighbouring valid sweep points where tracking saw a branch end or start
    although the two counts agree (a death and a birth inside one interval).

    Returns
    -------
    list of int
        Positions ``i`` in the valid points (``values[valid]``): the interval between valid points
        ``i`` and ``i + 1`` — the ``extra`` argument of :func:`locate_count_changes`.
    """
    counts = np.asarray(counts)
    valid = np.ones(counts.size, dtype=bool) if valid is None else np.asarray(valid, dtype=bool)
    idx = np.nonzero(valid)[0]
    pos = {int(k): i for i, k in enumerate(idx)}
    out = set()
    for br in branches:
        i = pos.get(br.last)
        if i is not None and i + 1 < idx.size and counts[idx[i]] == counts[idx[i + 1]]:
            out.add(i)
        i = pos.get(br.first)
        if i is not None and i > 0 and counts[idx[i]] == counts[idx[i - 1]]:
            out.add(i - 1)
    return sorted(out)


# ---------------------------------------------------------------------------- quasi-static
@dataclass
class BranchAnalysis:
    """Branches, births and deaths of the quasi-static jump angles over one sweep.

    Attributes
    ----------
    jumps
        :class:`~xh_dae.analysis.jumps.JumpAngles` over the sorted sweep values.
    branches
        :func:`track_branches` result.
    events
        :class:`BranchEvent` s sorted by value.
    ref
        Index of the sweep point where the branches were named.
    """

    jumps: JumpAngles
    branches: list[Branch]
    events: list[BranchEvent]
    ref: int


def _pair_at(jumps: JumpAngles, b: CountBracket) -> tuple[int, float | None]:
    """Sweep index of the bracket end with more jumps, and the midpoint of its closest opposite pair."""
    side = b.interval if b.c_lo > b.c_hi else b.upper
    sel = jumps.index == side
    return side, _closest_pair(jumps.theta[sel], jumps.direction[sel])


def sweep_pair_angle(jumps: JumpAngles) -> Callable[[CountBracket], float | None]:
    """``pair_angle(bracket)`` for :func:`classify_events` from the sweep's own jumps (no new evaluation)."""
    return lambda b: _pair_at(jumps, b)[1]


def fold_guess(p, param: str, jumps: JumpAngles, fold: Callable) -> Callable[[CountBracket], float | None]:
    """``guess(bracket)`` for :func:`locate_count_changes`: the quasi-static fold nearest the bracket.

    Starts :func:`newton_fold` at the closest opposite pair of the bracket end with more jumps,
    θ0 = the pair's midpoint and k0 = k_end + the mean of the pair's :func:`fold_offset`
    (the fold normal form); returns the converged k, or ``None``.
    """
    def guess(b: CountBracket):
        side, theta = _pair_at(jumps, b)
        if theta is None:
            return None
        sel = np.nonzero(jumps.index == side)[0]
        th = jumps.theta[sel]
        near = sel[np.argsort(np.abs(wrap_angle(th - theta)))[:2]]
        k_side = float(jumps.values[side])
        off = fold_offset(jumps.theta[near], p, param, np.full(2, k_side))
        k0 = k_side + float(np.mean(off)) if np.all(np.isfinite(off)) else 0.5 * (b.lo + b.hi)
        if not b.lo <= k0 <= b.hi:
            k0 = 0.5 * (b.lo + b.hi)
        _, k, conv, _ = fold(np.array([theta]), np.array([k0]))
        return float(k[0]) if conv[0] and b.lo < k[0] < b.hi else None
    return guess


def quasi_static_count(p, param: str, values, grid: int = 720) -> np.ndarray:
    """Number of sign changes of F_n per revolution at each value of ``param`` (vectorised)."""
    return jump_angles(p, np.asarray(values, dtype=float), param, grid=grid, with_sensitivity=False).counts


def analyse_branches(p, values, param: str = "subsidence", ref: int = 0, rtol: float = 1e-10,
                     xtol: float = 1e-14, grid: int = 720, max_step: float = DEFAULT_MAX_STEP,
                     jumps: JumpAngles | None = None) -> BranchAnalysis:
    """Jump angles, branches and every birth/death of the quasi-static model over a sweep.

    Parameters
    ----------
    p
        Parameter mapping (``param`` is replaced by the sweep values).
    values
        Sweep values of ``param`` (sorted ascending).
    param
        Any numeric parameter.
    ref
        Sweep index where branches are named A, B, ... (see :func:`track_branches`).
    rtol
        Relative width of the count brackets (the fold Newton then polishes inside them).
    xtol
        Root tolerance [rad] of the jump angles.
    grid
        Crank-angle grid of the root scan.
    jumps
        Jump angles over ``values`` if already computed (same ``xtol``/``grid``).

    Returns
    -------
    BranchAnalysis
    """
    vals = np.asarray(values, dtype=float)
    if vals.size > 1 and np.any(np.diff(vals) <= 0):
        raise ValueError("analyse_branches: values must be strictly increasing")
    j = jumps if jumps is not None else jump_angles(p, vals, param, grid=grid, xtol=xtol)
    branches = track_branches(j, ref=ref, max_step=max_step)
    counts = j.counts
    extra = flagged_intervals(branches, counts)
    pair_angle = sweep_pair_angle(j)

    def fold(t0, k0):
        return newton_fold(p, param, t0, k0)

    brackets = locate_count_changes(lambda x: quasi_static_count(p, param, x, grid), vals, counts,
                                    rtol=rtol, extra=extra, guess=fold_guess(p, param, j, fold))
    events = classify_events(brackets, branches, vals, fold=fold, pair_angle=pair_angle)
    for e in events:
        log.debug("%s of %s at %s = %.15g (angle %.6f deg, %s)", e.kind, "/".join(e.branches) or "?", param,
                  e.value, math.degrees(e.theta), e.method)
    return BranchAnalysis(j, branches, events, ref)
