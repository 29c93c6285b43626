"""The rod-preload valley walk (:mod:`xh_dae.estimation.valley`) on a made-up rippled cost.

The cost here is a row of local minima along d·E·I = const, one every factor 1.25 in E·I (the
spacing the module documents), the lowest at index 0; the stand-in local fit goes to the
nearest minimum of the row. So the expected walks follow from the construction alone: from
minimum k the walk must end at 0 after |k| moves, every move keeps the preload d·E·I, and the
minimum holds once both neighbours are higher. The real fits it serves are tested in
``test_estimation_mismatch.py`` and by the recovery study.
"""

from __future__ import annotations

import math
from types import SimpleNamespace

import numpy as np
import pytest

from xh_dae.errors import SolverError
from xh_dae.estimation.parameters import ParameterVector, contact_bounds
from xh_dae.estimation.valley import WalkOptions, move_direction, neighbour, walk

EI0 = 50_000.0  # [N m^2] the lowest minimum of the made-up row
D0 = 3.0e-4  # [m]
STEP = math.log(1.25)


def _index(ei: float) -> float:
    return math.log(ei / EI0) / STEP


class Rippled:
    """A stand-in problem: ``cost`` is 1 + k² at the k-th minimum of the row (k = log(E·I/EI0)/log 1.25)."""

    def __init__(self, pvec, fail_at=None):
        self.pvec = pvec
        self.counters = SimpleNamespace(simulations=0)
        self.fail_at = fail_at

    def cost(self, u) -> float:
        k = _index(self.pvec.values(u)["rod_bending_stiffness"])
        return 1000.0 * (1.0 + k * k)

    def local(self, u0, max_evaluations):
        """Go to the nearest minimum of the row along the valley (the preload kept)."""
        self.counters.simulations += 10
        v = self.pvec.values(u0)
        k = round(_index(v["rod_bending_stiffness"]))
        if self.fail_at is not None and k == self.fail_at:
            raise SolverError("made-up failure")
        ei = EI0 * 1.25 ** k
        x = u0.copy()
        x[self.pvec.index("rod_bending_stiffness")] = self.pvec.items[self.pvec.index("rod_bending_stiffness")].to_u(ei)
        x[self.pvec.index("subsidence")] = self.pvec.items[self.pvec.index("subsidence")].to_u(
            D0 * EI0 / ei)
        return SimpleNamespace(x=x)


@pytest.fixture
def pvec(default_params):
    return ParameterVector(default_params, ["subsidence", "reciprocating_mass", "rod_bending_stiffness"])


def _at(pvec, k: int) -> SimpleNamespace:
    ei = EI0 * 1.25 ** k
    return SimpleNamespace(x=pvec.to_u({"subsidence": D0 * EI0 / ei, "reciprocating_mass": 60.0,
                                        "rod_bending_stiffness": ei}))


@pytest.mark.parametrize("k0", [-2, -1, 1, 2])
def test_walk_ends_at_the_lowest_minimum_of_the_row(pvec, k0):
    p = Rippled(pvec)
    res, rep = walk(p, p.local, _at(pvec, k0))
    v = pvec.values(res.x)
    assert _index(v["rod_bending_stiffness"]) == pytest.approx(0.0, abs=1e-9)
    # the preload d·E·I is that of the start (the walk moves along the valley only)
    assert v["subsidence"] * v["rod_bending_stiffness"] == pytest.approx(D0 * EI0, rel=1e-9)
    assert rep["moved"] and rep["held"]
    moves = [s for s in rep["steps"] if s["lower"]]
    assert len(moves) == abs(k0)
    # the way back is never retried: at most one wrong-direction try (first try upwards from below
    # needs none; from above, ×1.25 is tried first and is higher) and the overshoot at the end,
    # three points (WalkOptions.exponents 1, ½, 2: the next one is tried when the nearer ones are
    # no lower; the half step goes back to the same minimum of this row)
    assert len(rep["steps"]) <= abs(k0) + 4
    assert rep["simulations"] == 10 * (len(rep["steps"]) + len(moves))


def test_a_minimum_whose_neighbours_are_higher_holds(pvec):
    p = Rippled(pvec)
    res, rep = walk(p, p.local, _at(pvec, 0))
    assert rep["held"] and not rep["moved"]
    # both neighbours, then the half steps and the next points each way (exponents 1, ½, 2), all
    # no lower (the half steps return to the start's minimum)
    assert [round(s["factor"], 6) for s in rep["steps"]] == [1.25, 0.8, round(1.25 ** 0.5, 6),
                                                              round(1.25 ** -0.5, 6), 1.5625, 0.64]
    assert np.array_equal(res.x, _at(pvec, 0).x)
    _, rep = walk(p, p.local, _at(pvec, 0), WalkOptions(exponents=(1.0,)))
    assert rep["held"] and [round(s["factor"], 6) for s in rep["steps"]] == [1.25, 0.8]


class NotMonotone(Rippled):
    """A row whose start (k = −1) has higher neighbours at k = 0 and −2 and the lowest minimum at
    k = 1 (the shape measured on a one-revolution record: χ² 16 at the start, higher at × 1.25,
    the truth at × 1.25²). The points beyond the E·I bounds move onto them (k = −3 → −2, 3 → 3)."""

    COSTS = {-3: 30.0, -2: 19.8, -1: 16.0, 0: 27.0, 1: 0.9, 2: 1.7, 3: 2.5}

    def cost(self, u) -> float:
        return 1000.0 * self.COSTS[round(_index(self.pvec.values(u)["rod_bending_stiffness"]))]


def test_the_next_valley_point_is_tried_when_the_nearer_one_is_higher(pvec):
    p = NotMonotone(pvec)
    res, rep = walk(p, p.local, _at(pvec, -1))
    assert _index(pvec.values(res.x)["rod_bending_stiffness"]) == pytest.approx(1.0, abs=1e-9)
    assert rep["held"] and rep["moves"] == 1
    # both ±1, ±½ (the stand-in fit goes to k = 0 and −2, higher), then both ±2 (k = 1 lower);
    # from k = 1 onwards: k = 2, the half step (to k = 2 again) and k = 3, all higher (the way
    # back is not retried)
    h, hi = round(1.25 ** 0.5, 6), round(1.25 ** -0.5, 6)
    assert [round(s["factor"], 6) for s in rep["steps"]] == [1.25, 0.8, h, hi, 1.5625, 0.64, 1.25, h, 1.5625]
    # with the next point only the start holds: the shape that accepted a wrong basin
    res, rep = walk(p, p.local, _at(pvec, -1), WalkOptions(exponents=(1.0,)))
    assert rep["held"] and not rep["moved"]


def test_walk_stops_at_a_minimum_that_explains_the_data(pvec):
    p = Rippled(pvec)
    # cost at k = -1 is 2000: stop there, and do not try its neighbour
    res, rep = walk(p, p.local, _at(pvec, -2), stop_cost=2000.5)
    assert _index(pvec.values(res.x)["rod_bending_stiffness"]) == pytest.approx(-1.0, abs=1e-9)
    assert len(rep["steps"]) == 1


def test_a_walk_cut_short_or_failing_does_not_hold(pvec):
    p = Rippled(pvec)
    _, rep = walk(p, p.local, _at(pvec, -3), WalkOptions(max_steps=1))
    assert rep["moved"] and not rep["held"]
    p = Rippled(pvec, fail_at=1)
    _, rep = walk(p, p.local, _at(pvec, 0))
    assert not rep["held"] and "error" in rep["steps"][0]


def test_neighbour_keeps_the_preload_and_respects_the_bounds(pvec):
    eit = pvec.items[pvec.index("rod_bending_stiffness")]
    u = _at(pvec, 0).x
    v = neighbour(pvec, u, 1.25)
    vals = pvec.values(v)
    assert vals["rod_bending_stiffness"] == pytest.approx(1.25 * EI0, rel=1e-12)
    assert vals["subsidence"] * vals["rod_bending_stiffness"] == pytest.approx(D0 * EI0, rel=1e-12)
    # just below the upper bound: the neighbour beyond it moves onto the bound only when that is
    # still at least half a step (a factor 1.25^0.5) away, otherwise there is none
    near = pvec.to_u({"subsidence": 1e-4, "reciprocating_mass": 60.0, "rod_bending_stiffness": eit.upper / 1.05})
    assert neighbour(pvec, near, 1.25) is None
    mid = pvec.to_u({"subsidence": 1e-4, "reciprocating_mass": 60.0, "rod_bending_stiffness": eit.upper / 1.15})
    assert pvec.values(neighbour(pvec, mid, 1.25))["rod_bending_stiffness"] == pytest.approx(eit.upper, rel=1e-9)


class Crossing(Rippled):
    """A row whose start's (k = −1) lower neighbour (k = −2) slides up past the start to k = 1 (the
    shape measured on a recovery hold-out record: the fit from one side of a minimum ended lower on
    the other side), with a higher upper neighbour (k = 0) and the lowest minimum at k = 2, inside
    the default E·I bounds (k = −2 … 2.7; the point beyond the upper one moves onto it, and the
    stand-in fit takes it to k = 3)."""

    COSTS = {-3: 40.0, -2: 25.0, -1: 16.0, 0: 20.0, 1: 5.0, 2: 0.9, 3: 2.0}

    def cost(self, u) -> float:
        return 1000.0 * self.COSTS[round(_index(self.pvec.values(u)["rod_bending_stiffness"]))]

    def local(self, u0, max_evaluations):
        if round(_index(self.pvec.values(u0)["rod_bending_stiffness"])) == -2:
            u0 = neighbour(self.pvec, u0, 1.25 ** 3)  # slides to k = 1
        return super().local(u0, max_evaluations)


def test_the_walk_goes_on_in_the_direction_it_moved(pvec):
    p = Crossing(pvec)
    res, rep = walk(p, p.local, _at(pvec, -1))
    # from k = 1 (reached from the lower neighbour) the walk must go on upwards to k = 2; a
    # direction taken from the neighbour's side (downwards) finds k = 0 and -1 higher and stops at
    # k = 1 (cost 5000)
    assert _index(pvec.values(res.x)["rod_bending_stiffness"]) == pytest.approx(2.0, abs=1e-9)
    assert rep["held"] and rep["moves"] == 2


@pytest.fixture
def nuisance_pvec(default_params):
    names = ["subsidence", "reciprocating_mass", "rod_bending_stiffness", "restitution", "guide_clearance",
             "contact_stiffness", "crosshead_mass"]
    return ParameterVector(default_params, names, bounds={n: contact_bounds(n, default_params) for n in names[3:]},
                           contact=names[3:], phase=True, biases=["a_y3 [m/s^2]"], gains=["a_y3 [m/s^2]"])


def test_neighbour_resets_the_contact_gain_and_crosshead_nuisances(nuisance_pvec):
    pv = nuisance_pvec
    init = {it.name: it.initial for it in pv.items}
    fitted = {"subsidence": D0, "reciprocating_mass": 84.0, "rod_bending_stiffness": EI0, "restitution": 0.42,
              "guide_clearance": 0.9 * init["guide_clearance"] + 1e-4, "contact_stiffness": 0.3 * init["contact_stiffness"],
              "crosshead_mass": 112.0, "phase": 0.3, "bias:a_y3 [m/s^2]": 0.04, "gain:a_y3 [m/s^2]": 1.31}
    u = pv.to_u(fitted)
    kept = pv.values(neighbour(pv, u, 1.25))  # without reset: only d and E·I move
    reset = pv.values(neighbour(pv, u, 1.25, reset=True))
    for vals in (kept, reset):
        assert vals["subsidence"] * vals["rod_bending_stiffness"] == pytest.approx(D0 * EI0, rel=1e-12)
        for n in ("reciprocating_mass", "phase", "bias:a_y3 [m/s^2]"):
            assert vals[n] == pytest.approx(fitted[n], rel=1e-12, abs=1e-15)
    for n in ("restitution", "guide_clearance", "contact_stiffness", "crosshead_mass", "gain:a_y3 [m/s^2]"):
        assert kept[n] == pytest.approx(fitted[n], rel=1e-12)
    for n in ("restitution", "guide_clearance", "contact_stiffness", "gain:a_y3 [m/s^2]"):
        assert reset[n] == pytest.approx(init[n], rel=1e-12)
    # the parameter set's proportion of crosshead to reciprocating mass, at the fitted m3
    assert reset["crosshead_mass"] == pytest.approx(84.0 * init["crosshead_mass"] / init["reciprocating_mass"],
                                                    rel=1e-12)


def test_neighbour_resets_the_crosshead_mass_to_its_initial_value_without_a_fitted_m3(default_params):
    names = ["subsidence", "rod_bending_stiffness", "crosshead_mass"]
    pv = ParameterVector(default_params, names, bounds={"crosshead_mass": contact_bounds("crosshead_mass", default_params)},
                         contact=["crosshead_mass"])
    u = pv.to_u({"subsidence": D0, "rod_bending_stiffness": EI0, "crosshead_mass": 112.0})
    x0 = pv.items[pv.index("crosshead_mass")].initial
    assert pv.values(neighbour(pv, u, 1.25, reset=True))["crosshead_mass"] == pytest.approx(x0, rel=1e-12)


class Sticky(Rippled):
    """The stand-in fit from a point whose gain is not 1 returns to ``home`` (the measured failure:
    a neighbour that keeps a wrong minimum's nuisances ends in a wrong basin again); from a point
    with the gain at 1 it goes to the nearest minimum of the row as in :class:`Rippled`."""

    def __init__(self, pvec, home):
        super().__init__(pvec)
        self.home = home

    def local(self, u0, max_evaluations):
        if abs(self.pvec.values(u0)["gain:a_y3 [m/s^2]"] - 1.0) > 1e-12:
            self.counters.simulations += 10
            return SimpleNamespace(x=self.home.copy())
        return super().local(u0, max_evaluations)


def test_a_neighbour_that_keeps_the_nuisances_is_fitted_again_with_them_reset(default_params):
    pv = ParameterVector(default_params, ["subsidence", "reciprocating_mass", "rod_bending_stiffness"],
                         gains=["a_y3 [m/s^2]"])
    ei = EI0 * 1.25 ** -2
    start = SimpleNamespace(x=pv.to_u({"subsidence": D0 * EI0 / ei, "reciprocating_mass": 60.0,
                                       "rod_bending_stiffness": ei, "gain:a_y3 [m/s^2]": 1.3}))
    p = Sticky(pv, start.x)
    res, rep = walk(p, p.local, start)
    # k = -2 -> -1 by the reset neighbour (the one as fitted returns home), then -1 -> 0 as fitted
    assert _index(pv.values(res.x)["rod_bending_stiffness"]) == pytest.approx(0.0, abs=1e-9)
    assert rep["held"] and rep["moves"] == 2
    assert [(round(s["factor"], 6), s["reset"], s["lower"]) for s in rep["steps"][:2]] == [(1.25, False, False),
                                                                                         (1.25, True, True)]
    # without the reset the start holds: every neighbour returns home
    _, rep = walk(p, p.local, start, WalkOptions(reset=False))
    assert rep["held"] and not rep["moved"] and not any(s["reset"] for s in rep["steps"])


def test_neighbour_leaves_a_crosshead_mass_that_is_a_target(default_params):
    """A crosshead mass the user fits as a target (not as a nuisance) is an estimate, not reset."""
    names = ["subsidence", "reciprocating_mass", "rod_bending_stiffness", "crosshead_mass"]
    pv = ParameterVector(default_params, names, bounds={"crosshead_mass": contact_bounds("crosshead_mass", default_params)})
    u = pv.to_u({"subsidence": D0, "reciprocating_mass": 84.0, "rod_bending_stiffness": EI0, "crosshead_mass": 70.0})
    assert pv.values(neighbour(pv, u, 1.25, reset=True))["crosshead_mass"] == pytest.approx(70.0, rel=1e-12)


@pytest.mark.parametrize("ei_to, factor, expected", [
    (EI0 * 1.05, 0.8, -1),     # E·I barely changed (a twentieth of a step up): the neighbour's side counts
    (EI0 * 1.05, 1.25, 1),
    (EI0 / 1.05, 1.25, 1),
    (EI0 / 1.05, 0.8, -1),
    (EI0 * 1.2, 0.8, 1),       # a move of most of a step: its own sign, whatever side it came from
    (EI0 / 1.2, 1.25, -1),
    (EI0 * 1.25 ** 0.5 * 1.001, 0.8, 1),  # just beyond half a step (ratio ** ½): the move
    (EI0 * 1.25 ** 0.5 / 1.001, 0.8, -1),  # just inside it: the factor
])
def test_move_direction_follows_the_move_unless_it_is_under_half_a_step(ei_to, factor, expected):
    assert move_direction(EI0, ei_to, factor, 1.25) == expected


def _many(problem):
    """A stand-in ``local_many``: the same local fits one after the other (a failure returned, as
    :func:`~xh_dae.estimation.local.local_fits` returns it), with a record of the starts."""
    calls = []

    def many(starts, max_evaluations):
        calls.append(len(starts))
        out = []
        for v in starts:
            try:
                out.append(problem.local(v, max_evaluations))
            except SolverError as e:
                out.append(e)
        return out
    return many, calls


def _same_walk(a, b):
    (ra, pa), (rb, pb) = a, b
    assert np.array_equal(ra.x, rb.x)
    assert {k: v for k, v in pa.items() if k not in ("simulations", "speculative")} == \
           {k: v for k, v in pb.items() if k not in ("simulations", "speculative")}


@pytest.mark.parametrize("kind, k0", [(kind, k0) for kind in ("rippled", "crossing", "failing", "sticky")
                                      for k0 in (-3, -2, -1, 0, 1, 2)
                                      if not (kind == "crossing" and k0 < -2)])  # its row starts at k = -3
def test_fits_made_ahead_side_by_side_leave_the_walk_unchanged(default_params, k0, kind):
    """With ``local_many`` the walk must take the same steps, in the same order, and end at the
    same point as without it (the construction of each stand-in fixes the walk; the speculative
    fits only change what runs when)."""
    pv = ParameterVector(default_params, ["subsidence", "reciprocating_mass", "rod_bending_stiffness"],
                         gains=["a_y3 [m/s^2]"])
    ei = EI0 * 1.25 ** k0
    start = SimpleNamespace(x=pv.to_u({"subsidence": D0 * EI0 / ei, "reciprocating_mass": 60.0,
                                       "rod_bending_stiffness": ei, "gain:a_y3 [m/s^2]": 1.3}))
    make = {"rippled": lambda: Rippled(pv), "crossing": lambda: Crossing(pv),
            "failing": lambda: Rippled(pv, fail_at=k0 + 1), "sticky": lambda: Sticky(pv, start.x)}[kind]
    for stop in (0.0, 2000.5):
        serial = make()
        plain = walk(serial, serial.local, start, stop_cost=stop)
        ahead = make()
        many, calls = _many(ahead)
        got = walk(ahead, ahead.local, start, stop_cost=stop, local_many=many)
        _same_walk(plain, got)
        assert all(n == 2 for n in calls)  # fits made ahead go two at a time
        if neighbour(pv, start.x, 1.25) is not None and neighbour(pv, start.x, 0.8) is not None:
            assert calls  # both neighbours of the start exist: they were fitted side by side
        assert got[1]["speculative"] >= 0
        # every fit of the serial walk was made, and at most the speculative ones besides
        assert ahead.counters.simulations >= serial.counters.simulations
