r"""What a real accelerometer chain does to a clean acceleration record (pure functions, SI units).

Each function takes a sampled signal :math:`x_k = x(t_k)`, :math:`t_k = k / f_s`, and returns a
new array; none changes its input. :func:`measure` applies them in the order of a measurement
chain,

.. math::

    y = \mathrm{LP}\bigl(g\,(x + h)\bigr) + e + b,

where :math:`h` are machine harmonics picked up with the crosshead's motion (:func:`harmonics`),
:math:`g` is the sensor's gain error (:func:`gain_error`), LP the causal anti-alias low-pass of the
acquisition (:func:`lowpass`), :math:`e` noise after the filter (white, or AR(1) coloured noise,
:func:`ar1_noise`) and :math:`b` a constant offset (:func:`add_bias`).

Anti-alias low-pass: a digital Butterworth filter of order :math:`N` and cutoff :math:`f_c`
(:func:`scipy.signal.butter`, bilinear transform prewarped at :math:`f_c`, so
:math:`|H(f_c)| = 1/\sqrt 2` and :math:`H(0) = 1`), run causally as second-order sections
(:func:`scipy.signal.sosfilt`). It starts in steady state for the first value, ``zi = sosfilt_zi ×
x[0]``, as if the signal had been :math:`x_0` forever, so a record does not begin with the
filter's step response. Like any causal filter it delays the signal: at low frequency by the
group delay :math:`\tau(0) = \sum_{k=1}^{N} \sin\bigl(\tfrac{(2k-1)\pi}{2N}\bigr) / \omega_a`,
:math:`\omega_a = 2 f_s \tan(\pi f_c / f_s)` (0.20 ms for :math:`N = 4`, :math:`f_c` = 2 kHz at
20 kHz).

AR(1) noise: :math:`e_k = \rho\, e_{k-1} + \sigma \sqrt{1 - \rho^2}\, w_k`, :math:`w_k \sim
\mathcal N(0, 1)`, started from the stationary distribution :math:`e_0 \sim \mathcal N(0,
\sigma^2)`, so every sample has standard deviation :math:`\sigma` and the lag-*j*
autocorrelation is :math:`\rho^j`.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from scipy import signal


def lowpass(x, rate: float, cutoff: float, order: int = 4) -> np.ndarray:
    """Causal Butterworth low-pass of ``x``, started in steady state from ``x[0]`` (module doc).

    Parameters
    ----------
    x
        Signal samples at ``rate``.
    rate
        Sampling rate :math:`f_s` [Hz].
    cutoff
        Cutoff frequency :math:`f_c` [Hz] (-3 dB), ``0 < cutoff < rate / 2``.
    order
        Filter order :math:`N` (≥ 1).

    Returns
    -------
    ndarray
        The filtered signal, same length as ``x``.

    Raises
    ------
    ValueError
        If the cutoff is not below the Nyquist frequency or the order is not positive.
    """
    x = np.asarray(x, dtype=float)
    if not 0 < cutoff < rate / 2:
        raise ValueError(f"cutoff {cutoff:g} Hz must lie in (0, {rate / 2:g}) Hz (the Nyquist frequency of "
                         f"{rate:g} Hz)")
    if int(order) < 1:
        raise ValueError(f"order must be >= 1, got {order}")
    if x.size == 0:
        return x.copy()
    sos = signal.butter(int(order), cutoff, btype="low", fs=rate, output="sos")
    y, _ = signal.sosfilt(sos, x, zi=signal.sosfilt_zi(sos) * x[0])
    return y


def lowpass_group_delay(rate: float, cutoff: float, order: int = 4) -> float:
    """Group delay at zero frequency [s] of :func:`lowpass` (the closed form of the module doc)."""
    k = np.arange(1, int(order) + 1)
    omega_a = 2 * rate * np.tan(np.pi * cutoff / rate)
    return float(np.sum(np.sin((2 * k - 1) * np.pi / (2 * int(order)))) / omega_a)


def gain_error(x, factor: float) -> np.ndarray:
    """The signal seen through a sensor whose sensitivity is off by ``factor`` (1 = exact).

    Parameters
    ----------
    x
        Signal samples (any unit).
    factor
        Ratio of the actual to the nominal sensitivity [-], e.g. 1.05 for a sensor reading 5 % high.

    Returns
    -------
    ndarray
        ``factor * x``.
    """
    return float(factor) * np.asarray(x, dtype=float)


def add_bias(x, offset: float) -> np.ndarray:
    """The signal plus a constant sensor offset.

    Parameters
    ----------
    x
        Signal samples [m/s²].
    offset
        Offset [m/s²].

    Returns
    -------
    ndarray
        ``x + offset``.
    """
    return np.asarray(x, dtype=float) + float(offset)


def ar1_noise(n: int, sigma: float, rho: float, rng: np.random.Generator) -> np.ndarray:
    """Stationary AR(1) noise with standard deviation ``sigma`` and lag-one correlation ``rho``.

    Parameters
    ----------
    n
        Number of samples.
    sigma
        Stationary standard deviation σ (unit of the signal, e.g. m/s²), ≥ 0.
    rho
        Lag-one autocorrelation ρ, ``-1 < rho < 1`` (0: white noise).
    rng
        Seeded generator (``numpy.random.default_rng(seed)``); ``n`` standard normal draws are taken.

    Returns
    -------
    ndarray
        ``e`` with :math:`e_k = \\rho e_{k-1} + \\sigma\\sqrt{1-\\rho^2} w_k`, :math:`e_0 \\sim N(0, \\sigma^2)`.

    Raises
    ------
    ValueError
        If ``rho`` is outside (-1, 1) or ``sigma`` is negative.
    """
    if not -1 < rho < 1:
        raise ValueError(f"rho must lie in (-1, 1), got {rho}")
    if not sigma >= 0:
        raise ValueError(f"sigma must be >= 0, got {sigma}")
    n = int(n)
    w = rng.standard_normal(n)
    if n == 0:
        return w
    e0 = sigma * w[0]
    rest, _ = signal.lfilter([sigma * np.sqrt(1 - rho * rho)], [1.0, -rho], w[1:], zi=[rho * e0])
    return np.concatenate([[e0], rest])


def harmonics(t, frequency: float, orders: Sequence[float], amplitudes: Sequence[float],
              phases: Sequence[float] | None = None) -> np.ndarray:
    """Machine harmonics: :math:`\\sum_j A_j \\sin(2\\pi\\, n_j f\\, t + \\varphi_j)`.

    Parameters
    ----------
    t
        Sample times [s].
    frequency
        Running frequency *f* of the machine [Hz] (``speed_rpm / 60``).
    orders
        Multiples :math:`n_j` of the running frequency [-] (1 = once per revolution).
    amplitudes
        Amplitudes :math:`A_j` (unit of the signal, e.g. m/s²), one per order.
    phases
        Phases :math:`\\varphi_j` [rad] at ``t = 0``, one per order (default 0).

    Returns
    -------
    ndarray
        The sum, same length as ``t``.

    Raises
    ------
    ValueError
        If the lengths of ``orders``, ``amplitudes`` and ``phases`` differ.
    """
    t = np.asarray(t, dtype=float)
    orders = np.asarray(orders, dtype=float)
    amplitudes = np.asarray(amplitudes, dtype=float)
    phases = np.zeros_like(orders) if phases is None else np.asarray(phases, dtype=float)
    if not orders.shape == amplitudes.shape == phases.shape:
        raise ValueError(f"orders, amplitudes and phases must have the same length, got {orders.size}, "
                         f"{amplitudes.size} and {phases.size}")
    out = np.zeros_like(t)
    for n_j, a_j, p_j in zip(orders, amplitudes, phases):
        out += a_j * np.sin(2 * np.pi * n_j * frequency * t + p_j)
    return out


def measure(x, rate: float, *, gain: float = 1.0, cutoff: float | None = None, order: int = 4,
            noise_sigma: float = 0.0, rho: float = 0.0, bias: float = 0.0, harmonic=None,
            rng: np.random.Generator | None = None) -> np.ndarray:
    """The record a sensor chain makes of the clean signal ``x`` (the order of the module doc).

    Parameters
    ----------
    x
        Clean acceleration samples [m/s²] at ``rate`` [Hz], starting at ``t = 0``.
    gain
        Gain error factor [-] (:func:`gain_error`).
    cutoff, order
        Anti-alias low-pass cutoff [Hz] and order (:func:`lowpass`); ``cutoff=None``: no filter.
    noise_sigma, rho
        Noise standard deviation [m/s²] and lag-one correlation (0: white), added after the filter
        (:func:`ar1_noise`).
    bias
        Sensor offset [m/s²] (:func:`add_bias`).
    harmonic
        ``(frequency [Hz], orders, amplitudes [m/s²], phases [rad])`` of machine harmonics added to
        the clean signal (:func:`harmonics`), or ``None``.
    rng
        Generator of the noise; required if ``noise_sigma > 0``.

    Returns
    -------
    ndarray
        The measured signal [m/s²].
    """
    y = np.asarray(x, dtype=float)
    if harmonic is not None:
        freq, orders, amps, phases = harmonic
        y = y + harmonics(np.arange(y.size) / rate, freq, orders, amps, phases)
    y = gain_error(y, gain)
    if cutoff is not None:
        y = lowpass(y, rate, cutoff, order)
    if noise_sigma > 0:
        if rng is None:
            raise ValueError("noise_sigma > 0 needs a seeded generator rng")
        y = y + ar1_noise(y.size, noise_sigma, rho, rng)
    return add_bias(y, bias)
