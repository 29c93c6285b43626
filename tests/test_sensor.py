"""Sensor-chain functions (xh_dae.estimation.sensor) against closed forms.

References:

* Butterworth low-pass: H(0) = 1 and |H(fc)| = 1/sqrt(2) (scipy's bilinear design is prewarped at
  fc); the group delay at zero frequency of an order-N Butterworth filter with (prewarped) analog
  cutoff omega_a is sum_k sin((2k-1) pi / 2N) / omega_a (the poles omega_a exp(i theta_k):
  tau(0) = sum_k -Re(p_k) / |p_k|^2); the bilinear map has unit slope at DC, so the digital filter's
  tau(0) is the same expression with omega_a = 2 fs tan(pi fc / fs).
* AR(1) with stationary sigma and lag-one coefficient rho: Var = sigma^2, lag-j autocorrelation
  rho^j. Sampling errors (n samples, Bartlett): sd(s^2)/sigma^2 = sqrt(2 (1 + rho^2) / ((1 - rho^2) n)),
  sd(r_1) = sqrt((1 - rho^2) / n); the tolerances are 5 of these standard deviations.
* Harmonics: a sinusoid of A sin(2 pi f t + phi) sampled over an integer number of its periods
  puts 2|X_k|/n = A at bin k = f n / fs exactly.
"""

from __future__ import annotations

import numpy as np
import pytest

from xh_dae.estimation import sensor

RATE = 20_000.0


def _amp_phase(y, t, f):
    """Least-squares amplitude and phase of y ≈ A sin(2 pi f t + phi) (+ a constant)."""
    M = np.column_stack([np.sin(2 * np.pi * f * t), np.cos(2 * np.pi * f * t), np.ones_like(t)])
    (a, b, _), *_ = np.linalg.lstsq(M, y, rcond=None)
    return float(np.hypot(a, b)), float(np.arctan2(b, a))


def test_lowpass_dc_gain_one_and_steady_start():
    # a constant stays exactly constant: the filter starts in steady state for x[0] and H(0) = 1
    y = sensor.lowpass(np.full(500, 3.7), RATE, 2000.0, order=4)
    np.testing.assert_allclose(y, 3.7, rtol=1e-12)
    # a step from the initial level settles at the new level (DC gain 1)
    x = np.r_[np.full(100, -1.0), np.full(4000, 2.5)]
    y = sensor.lowpass(x, RATE, 3000.0, order=6)
    np.testing.assert_allclose(y[:100], -1.0, rtol=1e-12)
    assert abs(y[-1] - 2.5) < 1e-9


@pytest.mark.parametrize("order", [2, 4, 8])
@pytest.mark.parametrize("fc", [2000.0, 5000.0, 8000.0])
def test_lowpass_half_power_at_cutoff(order, fc):
    # a long sine at fc; the amplitude is read after the transient (first 2000 samples dropped)
    t = np.arange(40_000) / RATE
    y = sensor.lowpass(np.sin(2 * np.pi * fc * t), RATE, fc, order=order)
    amp, _ = _amp_phase(y[2000:], t[2000:], fc)
    assert amp == pytest.approx(1 / np.sqrt(2), rel=1e-6)


def test_lowpass_delays_the_signal_by_its_group_delay():
    fc, order, f = 2000.0, 4, 20.0
    tau = sensor.lowpass_group_delay(RATE, fc, order)
    assert tau == pytest.approx(2.6131259 / (2 * RATE * np.tan(np.pi * fc / RATE)), rel=1e-7)
    assert tau == pytest.approx(2.01e-4, rel=1e-2)  # the module doc's 0.20 ms
    t = np.arange(int(RATE)) / RATE  # 1 s = 20 periods of 20 Hz
    y = sensor.lowpass(np.sin(2 * np.pi * f * t), RATE, fc, order)
    amp, phi = _amp_phase(y[2000:], t[2000:], f)
    delay = -phi / (2 * np.pi * f)
    # causal: the output lags (positive delay); at f << fc the phase delay equals the group delay
    # to O((f/fc)^2) = 1e-4 relative
    assert delay > 0
    assert delay == pytest.approx(tau, rel=1e-3)
    assert amp == pytest.approx(1.0, abs=1e-6)


def test_lowpass_rejects_cutoff_above_nyquist():
    with pytest.raises(ValueError, match="Nyquist"):
        sensor.lowpass(np.zeros(10), RATE, 10_000.0)


def test_gain_and_bias_are_exact_and_do_not_modify_the_input():
    x = np.array([1.0, -2.0, 3.0])
    np.testing.assert_array_equal(sensor.gain_error(x, 1.1), 1.1 * x)
    np.testing.assert_array_equal(sensor.add_bias(x, -0.8), x - 0.8)
    np.testing.assert_array_equal(x, [1.0, -2.0, 3.0])


@pytest.mark.parametrize("rho", [0.5, 0.9])
def test_ar1_variance_and_lag_one_correlation(rho):
    n, sigma = 200_000, 2.0
    e = sensor.ar1_noise(n, sigma, rho, np.random.default_rng(12))
    # 5 standard deviations of the sample variance (relative) and of r_1 (module doc)
    tol_var = 5 * np.sqrt(2 * (1 + rho ** 2) / ((1 - rho ** 2) * n))
    tol_r1 = 5 * np.sqrt((1 - rho ** 2) / n)
    assert np.var(e) / sigma ** 2 == pytest.approx(1.0, abs=tol_var)
    d = e - e.mean()
    r1 = float(d[1:] @ d[:-1] / (d @ d))
    assert r1 == pytest.approx(rho, abs=tol_r1)
    r2 = float(d[2:] @ d[:-2] / (d @ d))
    assert r2 == pytest.approx(rho ** 2, abs=2 * tol_r1)


def test_ar1_is_stationary_from_the_first_sample_and_reproducible():
    # 4000 independent short series: the variance at k = 0 and k = 5 is sigma^2 already
    # (sd of the sample variance sqrt(2/4000) = 2.2 %; tolerance 5 sd = 11 %)
    rng = np.random.default_rng(3)
    E = np.array([sensor.ar1_noise(6, 1.5, 0.9, rng) for _ in range(4000)])
    for k in (0, 5):
        assert np.var(E[:, k]) / 1.5 ** 2 == pytest.approx(1.0, abs=0.11)
    a = sensor.ar1_noise(100, 1.0, 0.7, np.random.default_rng(99))
    b = sensor.ar1_noise(100, 1.0, 0.7, np.random.default_rng(99))
    np.testing.assert_array_equal(a, b)
    # rho = 0 is white noise with the generator's own normal draws
    np.testing.assert_allclose(sensor.ar1_noise(50, 2.0, 0.0, np.random.default_rng(5)),
                               2.0 * np.random.default_rng(5).standard_normal(50), rtol=1e-14)
    with pytest.raises(ValueError):
        sensor.ar1_noise(10, 1.0, 1.0, rng)


def test_harmonics_peak_at_their_bins():
    f_run, fs, revs = 10.0, 1000.0, 20  # 2 s: bin k = order x 20
    n = int(revs * fs / f_run)
    t = np.arange(n) / fs
    orders, amps, phases = [1, 3, 7], [0.5, 0.2, 1.1], [0.3, -1.0, 2.0]
    x = sensor.harmonics(t, f_run, orders, amps, phases)
    X = np.fft.rfft(x)
    mag = 2 * np.abs(X) / n
    peaks = sorted(np.argsort(mag)[-3:])
    assert peaks == [o * revs for o in orders]
    for o, a, p in zip(orders, amps, phases):
        k = o * revs
        assert mag[k] == pytest.approx(a, rel=1e-9)
        # rfft of A sin(wt + p) at its bin: (n A / 2) exp(i (p - pi/2))
        assert np.angle(X[k]) == pytest.approx(np.angle(np.exp(1j * (p - np.pi / 2))), abs=1e-9)
    others = np.delete(mag, [o * revs for o in orders])
    assert others.max() < 1e-10
    with pytest.raises(ValueError):
        sensor.harmonics(t, f_run, [1, 2], [1.0])


def test_measure_chain_order():
    # gain then low-pass then noise then bias: with a constant input the filter is transparent
    x = np.full(1000, 2.0)
    y = sensor.measure(x, RATE, gain=1.1, cutoff=4000.0, bias=0.5)
    np.testing.assert_allclose(y, 2.0 * 1.1 + 0.5, rtol=1e-12)
    rng = np.random.default_rng(1)
    y = sensor.measure(x, RATE, noise_sigma=0.3, rho=0.6, rng=rng)
    np.testing.assert_allclose(y - 2.0, sensor.ar1_noise(1000, 0.3, 0.6, np.random.default_rng(1)), rtol=1e-12)
    with pytest.raises(ValueError, match="rng"):
        sensor.measure(x, RATE, noise_sigma=0.1)
