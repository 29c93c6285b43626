r"""The rod-preload valley :math:`d\,EI = \text{const}`: its row of local minima, and the walk along it.

The quasi-static physics sees only the rod preload :math:`F_v = 3\,d\,EI/L^3`; d and E·I are
told apart by the dynamics, mainly by the rod's ringing after each impact (its natural
frequencies scale with :math:`\sqrt{EI}`). Along the valley the least-squares cost is therefore
rippled: it has a local minimum each time the ringing slips by one period against the impacts.
The minima lie about a factor 1.25 apart in E·I on the default machine, and the one at the truth
lies below its neighbours by far more than the noise allows. A fit that starts from a
smoothed-signal initialisation often ends in a neighbouring minimum, and further starts from the
same initialisation end there too, so agreement between such starts says nothing about the valley.

The walk (:func:`walk`) tests the minimum against its neighbours. From a fitted minimum, a local
fit starts from each neighbouring valley point: E·I multiplied or divided by ``ratio``, d divided
or multiplied by it (the preload kept), all other parameters as fitted; if that fit does not end
lower, a second starts from the same point with the contact and sensor-gain nuisances back at
their starting values and the crosshead mass back in the parameter set's proportion to the
reciprocating mass (:func:`neighbour`). The reset is there because a wrong minimum is often one
of the nuisances too (the gain and the crosshead mass trade against each other, since the
vertical inertia force scales with both), and a neighbour that keeps them can end in another
wrong basin even at the truth's E·I; it comes second because on a short record the reset point
can lie far from every basin the fitted nuisances lead to. The lower of the two
neighbours, if lower than the minimum, becomes the minimum, and the walk goes on in the direction
the move changed E·I (in the direction of the neighbour's factor when the move changed E·I by
less than half a step, ``ratio`` to the power ½: then the move says nothing of a direction).
Both are tried because a start between two basins can have a lower neighbour on each side, and
the first one tried may lead away from the truth; the direction
comes from the move, not from the neighbour's side, because the fit from a neighbour can end on
the other side of the minimum. Where neither is lower, the other valley points of
:attr:`WalkOptions.exponents` are tried (``ratio`` to the powers ½ and 2), since the spacing of
the row differs between records and the row is not monotone. A minimum that no neighbour among
them undercuts (or whose neighbours lie outside the bounds) *holds*; the walk stops early at a
minimum that explains the data. The neighbours' fits are capped at ``evaluations``
least-squares evaluations (a wrong basin need not be fitted to the end); one that ends lower is
continued to convergence. The records behind these rules: reports/estimation/discussion.md and
reports/estimation/mismatch/discussion.md.
"""

from __future__ import annotations

import logging
import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from ..errors import ParameterError, SolverError, UsageError

log = logging.getLogger(__name__)

SUBSIDENCE, STIFFNESS = "subsidence", "rod_bending_stiffness"


@dataclass
class WalkOptions:
    """Settings of :func:`walk`.

    ``ratio`` is the E·I factor between neighbouring valley points (the spacing of the ripple's
    minima, module doc); ``max_steps`` bounds the moves; ``evaluations`` caps a neighbour's fit;
    ``same`` is the relative cost difference below which a neighbour is no lower (the fits'
    ``ftol`` is 1e-6, and a neighbour that returns to the same minimum differs by less);
    ``exponents`` are the powers of ``ratio``, in the order tried, of the valley points each way
    before a minimum holds. The row is not monotone (a wrong minimum can have a higher neighbour at
    × 1.25 and the truth at × 1.25²) and its spacing differs between records (where the minima lie
    closer than × 1.25, that step jumps over the truth's basin and × 1.25^½ lands in it).
    A further point is tried only when the nearer ones are no lower. ``reset``: a neighbour whose
    fit does not end lower is fitted again from the same point with the nuisances reset
    (:func:`neighbour`; not when that is the same point, e.g. without nuisances).
    """

    ratio: float = 1.25
    max_steps: int = 6
    evaluations: int = 12
    same: float = 2e-3
    exponents: tuple[float, ...] = (1.0, 0.5, 2.0)
    reset: bool = True

    def validate(self) -> None:
        if not self.ratio > 1.0:
            raise UsageError(f"valley ratio {self.ratio} must be > 1", "e.g. 1.25")
        if self.max_steps < 0 or self.evaluations < 2:
            raise UsageError("valley max_steps must be >= 0 and evaluations >= 2", "e.g. 6 and 12")
        self.exponents = tuple(float(k) for k in self.exponents)
        if not self.exponents or not all(k > 0 for k in self.exponents):
            raise UsageError(f"valley exponents {self.exponents} must be positive and at least one",
                             "e.g. (1.0, 0.5, 2.0)")


def applicable(pvec) -> bool:
    """Whether the walk applies: both d and E·I are fitted."""
    return SUBSIDENCE in pvec.names and STIFFNESS in pvec.names


def neighbour(pvec, u: np.ndarray, factor: float, reset: bool = False) -> np.ndarray | None:
    r"""The valley point at E·I × ``factor``, d ÷ ``factor`` (preload kept), or None outside the bounds.

    A point beyond a bound is moved onto it if that still leaves a step of at least
    :math:`\sqrt{\text{factor}}` (half the spacing in log E·I); otherwise there is no neighbour.
    ``reset``: the contact nuisances (role ``"contact"``) and the sensor gains start at their
    initial values, and the crosshead mass fitted as a nuisance (role ``"inertia"``; not when it
    is a target of the fit) at the fitted reciprocating mass times the ratio of their initial
    values (at its initial value when the reciprocating mass is not fitted; module doc).
    """
    i_d, i_e = pvec.index(SUBSIDENCE), pvec.index(STIFFNESS)
    dit, eit = pvec.items[i_d], pvec.items[i_e]
    d, ei = dit.from_u(u[i_d]), eit.from_u(u[i_e])
    load = d * ei
    lo = max(eit.lower, load / dit.upper if dit.upper > 0 else eit.lower)
    hi = eit.upper if dit.lower <= 0 else min(eit.upper, load / dit.lower)
    target = float(np.clip(ei * factor, lo, hi))
    if abs(math.log(target / ei)) < 0.5 * abs(math.log(factor)):
        return None
    v = u.copy()
    v[i_e], v[i_d] = eit.to_u(target), dit.to_u(load / target)
    if reset:
        names = pvec.names
        for i, it in enumerate(pvec.items):
            if it.role == "contact" or it.name.startswith("gain:"):
                v[i] = it.to_u(it.initial)
        xit = pvec.items[pvec.index("crosshead_mass")] if "crosshead_mass" in names else None
        if xit is not None and xit.role == "inertia":
            x = xit.initial
            if "reciprocating_mass" in names:
                i_m = pvec.index("reciprocating_mass")
                x = pvec.items[i_m].from_u(u[i_m]) * xit.initial / pvec.items[i_m].initial
            v[pvec.index("crosshead_mass")] = xit.to_u(float(np.clip(x, xit.lower, xit.upper)))
    lo_u, hi_u = pvec.u_bounds
    return np.clip(v, lo_u, hi_u)


def move_direction(ei_from: float, ei_to: float, factor: float, ratio: float) -> int:
    """The walk's direction after a move from E·I ``ei_from`` to ``ei_to`` found from the neighbour at ``factor``.

    +1 (up in E·I) or −1: the sign of the move, or of ``log factor`` when the move changed E·I
    by less than half a step, :math:`|\\ln(EI_{to}/EI_{from})| < \\tfrac12 \\ln(\\mathrm{ratio})`
    (module doc).
    """
    change = math.log(ei_to / ei_from)
    if abs(change) < 0.5 * math.log(ratio):
        return 1 if factor > 1 else -1
    return 1 if change > 0 else -1


def walk(problem, local: Callable, res, options: WalkOptions | None = None, stop_cost: float = 0.0,
         local_many: Callable | None = None):
    """Walk along the rod-preload valley from the fitted minimum ``res`` (module doc).

    Parameters
    ----------
    problem
        The :class:`~xh_dae.estimation.problem.Problem` (its ``cost`` and ``pvec``).
    local
        ``local(u0, max_evaluations) -> least-squares result``: the optimiser's local fit
        (``max_evaluations`` None: to convergence).
    res
        The fitted minimum (a scipy ``least_squares`` result).
    options
        :class:`WalkOptions`.
    stop_cost
        The walk ends as soon as the minimum's cost is at most this (it explains the data).
    local_many
        ``local_many([u0, ...], max_evaluations) -> [result or exception, ...]``: capped fits side
        by side (:func:`~xh_dae.estimation.local.local_fits`), or None to make none ahead. With
        it the neighbours' capped fits that the walk may need next are fitted two at a time,
        ahead of the walk's rules, which then take them in their own order: the walk ends where
        it ends without it, and the fits it did not need are counted in ``speculative``.

    Returns
    -------
    res, report
        The lowest minimum found and a report: ``held`` (no neighbour of it is lower),
        ``moved``, ``moves``, ``steps`` (every neighbour fit: factor, whether its nuisances were
        reset, E·I, d and cost at its end, whether it was lower; or the error that stopped it),
        ``simulations``, ``speculative`` (capped fits made ahead and not needed).
    """
    o = options or WalkOptions()
    pvec = problem.pvec
    sims0 = problem.counters.simulations
    best, best_cost = res, float(problem.cost(res.x))
    steps, held = [], True
    ahead: dict[bytes, object] = {}  # capped fits made ahead (local_many), by start point
    unused = 0  # of them, the ones the walk did not need

    def point(factor, reset):
        v = neighbour(pvec, best.x, factor)
        if v is None or not reset:
            return v
        w = neighbour(pvec, best.x, factor, reset=True)
        return None if np.allclose(w, v, rtol=0.0, atol=1e-12) else w  # nothing to reset

    def prefetch(starts):
        """Capped fits from ``starts`` (start points or None) side by side, kept in ``ahead``."""
        todo = []
        for v in starts:
            if v is not None and v.tobytes() not in ahead and not any(np.array_equal(v, w) for w in todo):
                todo.append(v)
        if local_many is None or len(todo) < 2:
            return
        made = local_many(todo, o.evaluations)
        for v, got in zip(todo, made or ()):  # None: none made ahead after all
            ahead[v.tobytes()] = got

    def capped(v):
        got = ahead.pop(v.tobytes(), None)
        if got is None:
            return local(v, o.evaluations)
        if isinstance(got, Exception):
            raise got
        return got

    def lower_than_best(v):
        """Whether the capped fit from ``v`` (made ahead) ends lower; None if it was not made ahead."""
        got = ahead.get(v.tobytes()) if v is not None else None
        if got is None or isinstance(got, Exception):
            return None
        return float(problem.cost(got.x)) < best_cost * (1.0 - o.same)

    def attempt(factor):
        """The fit from ``best``'s neighbour at ``factor``, as fitted and then (``reset``) with the
        nuisances reset: (result, cost) of the first that ends lower, else None."""
        v = point(factor, False)
        if v is None:
            return None
        got = fit_from(v, factor, False)
        if got is None and o.reset:
            w = point(factor, True)
            if w is not None:
                got = fit_from(w, factor, True)
        return got

    def fit_from(v, factor, reset):
        """The fit from the neighbour ``v``: (result, cost) if it ends lower, else None."""
        nonlocal held
        try:
            trial = capped(v)
            cost = float(problem.cost(trial.x))
            lower = bool(cost < best_cost * (1.0 - o.same))
            if lower:  # a lower basin: fit it to the end
                trial = local(trial.x, None)
                cost = float(problem.cost(trial.x))
        except (SolverError, ParameterError) as e:
            steps.append({"factor": factor, "reset": reset, "error": str(e)})
            held = False
            return None
        values = pvec.values(trial.x)
        lower = lower and cost < best_cost
        steps.append({"factor": factor, "reset": reset, STIFFNESS: values[STIFFNESS],
                      SUBSIDENCE: values[SUBSIDENCE], "cost": cost, "lower": lower})
        log.info("valley neighbour at E*I x %.3g%s: cost %.6g (%s %.6g) at d = %.6g, E*I = %.6g", factor,
                 ", nuisances reset" if reset else "", cost, "lower than" if lower else "not below", best_cost,
                 values[SUBSIDENCE], values[STIFFNESS])
        return (trial, cost) if lower else None

    # both neighbours of the start: the walk moves to the lower one (a start between two basins
    # may have a lower neighbour on each side; the greedy first one can lead away from the truth)
    # (the further valley points each way only when the nearer ones are no lower: the row is not monotone)
    found = []
    for k in o.exponents:
        factors = [o.ratio ** (sign * k) for sign in (1, -1)]
        if local_many is not None:  # both sides' fits, then the resets of the sides not lower
            prefetch([point(f, False) for f in factors])
            if o.reset:
                prefetch([point(f, True) for f in factors if lower_than_best(point(f, False)) is False])
        for factor in factors:
            got = attempt(factor)
            if got is not None:
                found.append((got[1], got[0], factor))
                if got[1] <= stop_cost:
                    break
        if found:
            break

    moves, direction = 0, None
    if found:
        cost, trial, factor = min(found, key=lambda t: t[0])
        direction = move_direction(pvec.values(best.x)[STIFFNESS], pvec.values(trial.x)[STIFFNESS], factor,
                                   o.ratio)
        best, best_cost, moves = trial, cost, 1
    while direction is not None and best_cost > stop_cost:
        if moves >= o.max_steps:
            held = False  # the walk was cut short: the last minimum's neighbour is untested
            break
        unused += len(ahead)
        ahead.clear()  # made from the last minimum
        for k in o.exponents:  # on in the direction of the last move
            factor = o.ratio ** (direction * k)
            if local_many is not None and o.reset:  # the fit and its reset, which is next if it is not lower
                prefetch([point(factor, False), point(factor, True)])
            got = attempt(factor)
            if got is not None:
                break
        if got is None:
            break
        direction = move_direction(pvec.values(best.x)[STIFFNESS], pvec.values(got[0].x)[STIFFNESS], factor,
                                   o.ratio)
        best, best_cost = got
        moves += 1
    report = {"done": True, "ratio": o.ratio, "steps": steps, "moved": moves > 0, "held": held,
              "moves": moves, "cost": best_cost, "simulations": problem.counters.simulations - sims0,
              "speculative": unused + len(ahead)}
    return best, report
