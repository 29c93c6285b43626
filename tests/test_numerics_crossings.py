"""Zero crossings of sampled signals (:mod:`xh_dae.numerics.crossings`).

References:

* the Hermite interpolant of a cubic polynomial, sampled with its exact slope, *is* that cubic
  (a cubic Hermite interpolant reproduces cubics exactly), so its zeros are the polynomial's
  roots, known in closed form — here chosen as the factors (x − r₁)(x − r₂)(x − r₃);
* an independent route to the same zeros: bracketing each sign change of the interpolant on a
  fine sub-grid and refining it by ``scipy.optimize.brentq`` on the Hermite cubic written out
  from its four basis functions (Hermite 1809 / any numerical-analysis text: h₀₀ = (1 + 2s)(1 − s)²,
  h₁₀ = s(1 − s)², h₀₁ = s²(3 − 2s), h₁₁ = s²(s − 1)).
"""

from __future__ import annotations

import numpy as np
import pytest
from scipy.optimize import brentq

from xh_dae.numerics.crossings import hermite_interpolant, hermite_zeros, sign_changes


def _cubic(roots):
    p = np.poly(roots)
    return (lambda x: np.polyval(p, x)), (lambda x: np.polyval(np.polyder(p), x))


@pytest.mark.parametrize("roots, expected", [
    ((0.3, 0.4, 5.0), (0.3, 0.4)),         # two zeros in one interval, same sign at both ends
    ((0.2, 0.5, 0.7), (0.2, 0.5, 0.7)),    # three zeros in one interval with a sign change
    ((-1.0, 1.25, 1.75), (1.25, 1.75)),    # two zeros in the second interval
    ((0.5, 9.0, 10.0), (0.5,)),            # one sign change
])
def test_hermite_zeros_of_a_cubic_are_its_roots(roots, expected):
    f, fd = _cubic(roots)
    t = np.array([0.0, 1.0, 2.0])
    z, rising, interval = hermite_zeros(t, f(t), fd(t))
    np.testing.assert_allclose(z, expected, rtol=0, atol=1e-14)
    np.testing.assert_array_equal(rising, fd(z) > 0)
    np.testing.assert_array_equal(interval, np.floor(z).astype(int))


def _brentq_zeros(t, f, fd, sub=200):
    """Every zero of the Hermite interpolant by sign changes on a fine sub-grid and brentq."""
    out = []
    for i in range(t.size - 1):
        h = t[i + 1] - t[i]
        f0, d0, f1, d1 = f[i], fd[i] * h, f[i + 1], fd[i + 1] * h

        def H(s, f0=f0, d0=d0, f1=f1, d1=d1):
            return ((1 + 2 * s) * (1 - s) ** 2 * f0 + s * (1 - s) ** 2 * d0 + s * s * (3 - 2 * s) * f1
                    + s * s * (s - 1) * d1)

        s = np.linspace(0.0, 1.0, sub + 1)
        v = H(s)
        for k in np.nonzero(np.sign(v[:-1]) != np.sign(v[1:]))[0]:
            out.append(t[i] + h * brentq(H, s[k], s[k + 1], xtol=1e-15, rtol=4 * np.finfo(float).eps))
    return np.array(out)


def test_hermite_zeros_match_an_independent_root_finder():
    rng = np.random.default_rng(7)
    n_zeros = 0
    for _ in range(50):
        t = np.unique(rng.uniform(0.0, 0.4, 60))
        w, ph, off = rng.uniform(20, 300), rng.uniform(0, 6), rng.uniform(-0.9, 0.9)
        f, fd = np.sin(w * t + ph) + off, w * np.cos(w * t + ph)
        z, _, _ = hermite_zeros(t, f, fd)
        ref = _brentq_zeros(t, f, fd)
        assert z.size == ref.size
        np.testing.assert_allclose(z, ref, rtol=0, atol=1e-14)
        np.testing.assert_allclose(hermite_interpolant(t, f, fd)(z), 0.0, atol=1e-12)
        n_zeros += z.size
    assert n_zeros > 500


def test_sign_changes_of_a_sampled_sine():
    # zeros of sin(ω t + φ) are (kπ − φ)/ω; the 4-point cubic on a 1° grid is good to ~1e-9 s
    w, ph = 52.0, 0.3
    t = np.linspace(0.0, 2 * np.pi / w, 361)
    z, falling = sign_changes(t, np.sin(w * t + ph))
    exact = (np.pi * np.array([1, 2]) - ph) / w
    np.testing.assert_allclose(z, exact, rtol=0, atol=1e-9)
    np.testing.assert_array_equal(falling, [True, False])
