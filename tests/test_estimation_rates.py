"""Time derivatives of the model channels (:meth:`xh_dae.solvers.MechanismDAE.algebraic_rates`)
and how a fit asks for them (the phase column of :meth:`xh_dae.estimation.Problem.jacobian`).

Reference values come from independent routes:

* central differences in time of the simulated channels: the rates solve the algebraic equations
  for dz/dt exactly, so the differences converge to them as O(h²) (measured relative errors
  5.6e-3, 4.9e-4, 3.1e-5 of the norm at h = 1e-5, 2e-6, 5e-7 s on the default machine, a_y3);
* the rates computed with the simulation (``rates=True``) for the same run, against those
  computed afterwards from the run's states (``rates_later``), and the interpreted CasADi
  Function against the compiled one: the same arithmetic, so equal to round-off.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from xh_dae.estimation import ParameterVector, Problem, Simulator, load_dataset, synthesize
from xh_dae.io import write_csv
from xh_dae.parameters import load_parameter_set

PERIOD = 60.0 / 496.0
CHANNELS = ["a_y3 [m/s^2]", "a3 [m/s^2]"]


@pytest.fixture(scope="module")
def params():
    return load_parameter_set("default")


def test_rates_match_central_differences_in_time(params):
    sim = Simulator(params)
    grid = np.linspace(1e-3, PERIOD - 1e-3, 500)
    out = sim.simulate(params, grid, CHANNELS, rates=True)
    h = 5e-7  # s; the differences' error at this step is 3e-5 of the norm (module doc)
    ahead = sim.simulate(params, grid + h, CHANNELS).channels
    behind = sim.simulate(params, grid - h, CHANNELS).channels
    for c in CHANNELS:
        fd = (ahead[c] - behind[c]) / (2 * h)
        assert np.linalg.norm(fd - out.rates[c]) / np.linalg.norm(out.rates[c]) < 1e-3
    # computed afterwards from the same run's states: the same numbers
    later = sim.simulate(params, grid, CHANNELS).rates_later()
    for c in CHANNELS:
        assert np.array_equal(later[c], out.rates[c])
    # the interpreted Function (no C compiler) gives what the compiled one gives
    interpreted = Simulator(params, compiled=False).simulate(params, grid, CHANNELS, rates=True)
    for c in CHANNELS:
        np.testing.assert_allclose(interpreted.rates[c], out.rates[c], rtol=0,
                                   atol=1e-12 * np.max(np.abs(out.rates[c])))


@pytest.fixture(scope="module")
def record(params, tmp_path_factory):
    table, _ = synthesize(params.updated(subsidence=2e-4), noise=0.02, seed=5, cycles=1,
                          phase=math.radians(40.0), crank_angle=False)
    path = tmp_path_factory.mktemp("rates") / "rec.csv"
    write_csv(path, table)
    return load_dataset(path, period=PERIOD)


def test_the_phase_column_costs_no_simulation_at_the_last_evaluated_point(params, record):
    pv = ParameterVector(params, ["subsidence"], phase=True, biases=list(record.channels))
    u = pv.u0()
    phase = pv.names.index("phase")
    # the reference: rates simulated with the residual, as every evaluation once did
    eager = Problem(record, pv, Simulator(params))
    eager.evaluate(u, rates=True)
    ref = eager.jacobian(u)
    assert eager.counters.simulations == 2  # the base point and one forward difference
    # the last evaluation keeps its states: the Jacobian's phase column needs no new run
    lazy = Problem(record, pv, Simulator(params))
    assert lazy.evaluate(u).rates is None
    assert np.array_equal(lazy.jacobian(u), ref)
    assert lazy.counters.simulations == 2
    # at a point evaluated before another: its rates are simulated once more, with the same numbers
    other = Problem(record, pv, Simulator(params))
    other.evaluate(u)
    other.evaluate(u + 0.01)
    assert np.array_equal(other.jacobian(u)[:, phase], ref[:, phase])
    assert other.counters.simulations == 4  # u, u + 0.01, u's rates, one forward difference
    # new settings drop the kept states with the cache (a warm-up changes the states)
    other.set_warmup(2)
    other.evaluate(u)
    assert other._rates_later[0] == np.asarray(u, dtype=float).tobytes()
    other.set_warmup(1)
    assert other._rates_later == (None, None)
