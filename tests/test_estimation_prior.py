"""The sensor gains' Gaussian prior (:mod:`xh_dae.estimation.parameters`, "Prior"): its residual
rows, their Jacobian, the sandwich covariance's account of them, and the ``--gain-sigma`` option.

Reference values are closed forms: a prior row is :math:`(g - 1)/\\sigma_p`, its derivative
:math:`\\partial g/\\partial u / \\sigma_p`; the sandwich :math:`B^{-1} M B^{-1}` with unit residuals
and no lag is computed by hand from its definition.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from xh_dae.cli import fit as cli_fit
from xh_dae.errors import UsageError
from xh_dae.estimation import (GAIN_SIGMA, GAIN_SIGMA_RANGE, ParameterVector, Problem, Simulator, load_dataset,
                               synthesize)
from xh_dae.estimation.parameters import GAIN_PREFIX
from xh_dae.estimation.result import sandwich_covariance
from xh_dae.parameters import load_parameter_set

PERIOD = 60.0 / 496.0


@pytest.fixture(scope="module")
def params():
    return load_parameter_set("default")


@pytest.fixture(scope="module")
def data(params):
    table, _ = synthesize(params, noise=0.02, seed=5, cycles=1, crank_angle=True)
    return load_dataset(table, period=PERIOD)


def _problems(params, data, sigma):
    chans = list(data.channels)
    with_prior = ParameterVector(params, ["subsidence"], gains=chans, gain_sigma=sigma)
    without = ParameterVector(params, ["subsidence"], gains=chans)
    return Problem(data, with_prior, Simulator(params)), Problem(data, without, Simulator(params))


def test_prior_rows_follow_the_channels_and_leave_them_unchanged(params, data):
    p, q = _problems(params, data, 0.05)
    y3, x3 = data.channel_names
    values = {"subsidence": 2e-4, GAIN_PREFIX + y3: 1.1, GAIN_PREFIX + x3: 0.97}
    u = p.pvec.to_u(values)
    r, r0 = p.residual(u), q.residual(u)
    assert p.n_residuals == q.n_residuals + 2 == data.n * 2 + 2
    np.testing.assert_array_equal(r[:q.n_residuals], r0)
    np.testing.assert_allclose(r[-2:], [(1.1 - 1) / 0.05, (0.97 - 1) / 0.05], rtol=1e-12)
    # the band limit filters the channels only: the prior rows stay the closed form
    p.set_lowpass(300.0)
    np.testing.assert_allclose(p.residual(u)[-2:], [2.0, -0.6], rtol=1e-12)
    # χ² over the full band counts the prior: ½ Σ r² = ½ (data + 2² + 0.6²)
    assert p.full_cost(u) == pytest.approx(q.full_cost(u) + 0.5 * (4.0 + 0.36), rel=1e-12)


def test_prior_rows_of_the_jacobian_against_differences(params, data):
    p, q = _problems(params, data, 0.02)
    y3, x3 = data.channel_names
    u = p.pvec.to_u({"subsidence": 2e-4, GAIN_PREFIX + y3: 1.03, GAIN_PREFIX + x3: 1.0})
    J, J0 = p.jacobian(u), q.jacobian(u)
    np.testing.assert_allclose(J[:q.n_residuals], J0, rtol=1e-12, atol=0)
    for k, name in enumerate([y3, x3]):
        i = p.pvec.index(GAIN_PREFIX + name)
        h = 1e-6
        e = np.zeros(len(u))
        e[i] = h
        fd = (p.residual(u + e)[-2 + k] - p.residual(u - e)[-2 + k]) / (2 * h)
        assert J[-2 + k, i] == pytest.approx(fd, rel=1e-8)
        assert J[-2 + k, i] == pytest.approx(p.pvec.dx_du(u)[i] / 0.02, rel=1e-12)
        others = [j for j in range(len(u)) if j != i]
        assert np.all(J[-2 + k, others] == 0)


def test_no_prior_and_a_bad_standard_deviation(params, data):
    pv = ParameterVector(params, ["subsidence"], gains=list(data.channels))
    assert all(it.prior_sigma is None for it in pv.items)
    assert "prior" not in pv.items[-1].describe()
    described = ParameterVector(params, ["subsidence"], gains=["a_y3"], gain_sigma=0.05).items[-1].describe()
    assert described["prior"] == {"kind": "gaussian", "mean": 1.0, "sigma": 0.05}
    # the library checks the gains' prior against GAIN_SIGMA_RANGE, so fit() and a batch refuse
    # what --gain-sigma refuses: 1e-320 once reached the fit and failed there as "the simulation
    # returned NaN/Inf"; no gains fitted: a sigma is not looked at
    lo, hi = GAIN_SIGMA_RANGE
    for sigma in (0.0, -0.1, math.nan, math.inf, 1e-320, 0.5 * lo, 2 * hi, "abc"):
        with pytest.raises(UsageError, match=r"prior standard deviation .* is not in \[0.0001, 1\]"):
            ParameterVector(params, ["subsidence"], gains=["a_y3"], gain_sigma=sigma)
    assert ParameterVector(params, ["subsidence"], gains=["a_y3"], gain_sigma=lo).items[-1].prior_sigma == lo
    assert ParameterVector(params, ["subsidence"], gain_sigma=0.0).items[-1].name == "subsidence"
    # any other prior is checked where its row is made: finite and > 0
    bad = ParameterVector(params, ["subsidence"], gains=["a_y3"], gain_sigma=0.05)
    bad.items[-1].prior_sigma = 0.0
    with pytest.raises(UsageError, match="standard deviation"):
        Problem(data, bad, Simulator(params))


def test_sandwich_counts_the_prior_rows():
    """Lag 0: the meat is the channels' scores (added across the channel blocks, which hold the
    same samples) plus the prior row's information; computed here by hand. Without the prior row
    in the meat the variance in the prior's direction would be far smaller."""
    rng = np.random.default_rng(0)
    n_data, p = 200, 3
    J = np.vstack([rng.standard_normal((n_data, p)), [[0.0, 0.0, 20.0]]])  # one prior row on parameter 2
    r = np.ones(n_data + 1)
    cov = sandwich_covariance(J, r, [slice(0, 100), slice(100, 200)], lag=0)
    # lag 0 with two channel blocks of the same samples: scores add across the blocks
    scores = J[:100] + J[100:200]
    B = J.T @ J
    M = scores.T @ scores + np.outer(J[-1], J[-1])
    expected = np.linalg.inv(B) @ M @ np.linalg.inv(B) * (J.shape[0] / (J.shape[0] - p))
    np.testing.assert_allclose(cov, expected, rtol=1e-10)
    dropped = np.linalg.inv(B) @ (scores.T @ scores) @ np.linalg.inv(B) * (J.shape[0] / (J.shape[0] - p))
    assert cov[2, 2] > 1.5 * dropped[2, 2]


def test_gain_sigma_option(capsys):
    parser = cli_fit.build_parser()
    args = parser.parse_args(["x.csv"])
    assert args.gain_sigma is None and cli_fit._gain_prior(args) == GAIN_SIGMA
    assert cli_fit._gain_prior(parser.parse_args(["x.csv", "--gain-sigma", "0.02"])) == 0.02
    assert cli_fit._gain_prior(parser.parse_args(["x.csv", "--gain-sigma", "none"])) is None
    # the help states the library's default
    assert f"default {GAIN_SIGMA:g}:" in " ".join(parser.format_help().split())
    # no gains fitted: no prior, and none recorded in fit.json's configuration
    assert cli_fit._gain_prior(parser.parse_args(["x.csv", "--no-gain"])) is None
    # outside [1e-4, 1] (GAIN_SIGMA_RANGE): 1e-320 once reached the fit and failed there as
    # "the simulation returned NaN/Inf"; inf is no standard deviation ('none' says no prior)
    for bad in ("0", "-0.1", "nan", "abc", "inf", "1e-320", "2"):
        with pytest.raises(SystemExit) as e:  # argparse's usage error: exit 2, as every usage error
            cli_fit.main(["x.csv", "--gain-sigma", bad])
        assert e.value.code == 2
        assert "--gain-sigma" in capsys.readouterr().err
    # a prior for gains that are held: a usage error naming both options (exit 2), before any file is read
    assert cli_fit.main(["x.csv", "--no-gain", "--gain-sigma", "0.02"]) == 2
    err = capsys.readouterr().err
    assert "--gain-sigma" in err and "--no-gain" in err
