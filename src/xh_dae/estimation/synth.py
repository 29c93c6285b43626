r"""Synthetic accelerometer data from the DAE, with known truth (``xh-synth``).

Samples at :math:`t_k = k / f_s`, :math:`k = 0 \dots n-1`, covering ``cycles`` revolutions
(:math:`n = \lceil \text{cycles}\; T f_s \rceil`); the crank angle at sample *k* is
:math:`\theta_k = \omega t_k + \varphi_0` (``phase``). The model (contact guide, ``rod_modes``
rod functions) is integrated from the quasi-static start through ``warmup`` revolutions and
then *through all the sampled revolutions as they are* (no folding), at tighter tolerances than a
fit uses (rtol 1e-10 by default vs 1e-8) and with three warm-up revolutions (the fit: one, more
if its periodicity check asks), so that a fit does not see its own discretisation ("inverse
crime"): the two differ by 1e-3 to 1e-2 m/s² RMS (:data:`~xh_dae.estimation.simulate.DEFAULT_RTOL`),
far below the noise. Three
warm-up revolutions because the start-up transient of a light crosshead far sunk decays slowly
(25 kg at d = 0.8 mm: 0.4 m/s² RMS left after one revolution, 0.04 after two).

Noise: independent Gaussian white noise on each channel with standard deviation
``noise`` × RMS of the clean channel, from ``numpy.random.default_rng(seed)``; then a constant
``bias`` per channel. The crank-angle column (a key-phasor) is written unless
``crank_angle=False``.

Timestamp: with ``start_time`` (POSIX seconds, UTC) the record gets the column
``timestamp [UTC]``, the ISO 8601 time of every sample (:mod:`xh_dae.timestamps`), and the truth
its ``timestamp``; ``xh-report trend`` reads a record's time from it.

Varying speed and keyphasor: with ``speed_variation`` F > 0 the DAE is driven by the prescribed
:class:`~xh_dae.physics.drive.SpeedProfile` (speed ω̄(1 + F sin(ω̄t/K)), K = ``speed_period``
revolutions) through the warm-up and the sampled revolutions as they are — not a resampled
constant-speed run; the crank-angle column is then the drive's angle at each sample. ``keyphasor``
adds ``keyphasor [V]``: a 5-V pulse, one per revolution, whose rising edge crosses 2.5 V exactly
when θ crosses ``keyphasor_angle`` + 2πk (linear ramps of :data:`KEYPHASOR_RAMP_DEG` on either
side, high for :data:`KEYPHASOR_WIDTH_DEG`); the truth lists the pulse times and the speed of
every revolution between them.

Pressure: a parameter set with a ``pressure_card`` drives the model with the card's pressures;
``write_pressure=True`` adds the model's cylinder pressures at every sample (``p_head [Pa]`` and,
double-acting, ``p_crank [Pa]``; the DAE's own outputs, noise-free).
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence

import numpy as np
import pandas as pd

from .. import columns as C
from ..errors import UsageError
from ..physics.drive import DEFAULT_PERIOD_REVOLUTIONS, SpeedProfile
from ..physics.kinematics import crank_speed
from ..physics.rod import bending_stiffness
from ..timestamps import COLUMN, format_timestamp, sample_timestamps
from .dataset import MODEL_CHANNELS, channel_label
from .simulate import Simulator

DEFAULT_CHANNELS = (C.A_Y3, C.A3)
#: keyphasor pulse written by ``keyphasor=True``: high level [V], crank angle it stays high,
#: crank angle of each linear ramp [deg] (mid-level crossing at the keyphasor angle)
KEYPHASOR_VOLTS, KEYPHASOR_WIDTH_DEG, KEYPHASOR_RAMP_DEG = 5.0, 20.0, 2.0


def synthesize(params, *, noise: float = 0.05, seed: int = 0, rate: float = 10_000.0,
               cycles: float = 2, phase: float = 0.0, bias: Mapping | float | None = None,
               channels: Sequence[str] = DEFAULT_CHANNELS, rod_modes: int = 4, rtol: float = 1e-10,
               warmup: int = 3, crank_angle: bool = True, compiled="auto", write_pressure: bool = False,
               start_time: float | None = None, speed_variation: float = 0.0,
               speed_period: float | None = None, keyphasor: bool = False,
               keyphasor_angle: float = 0.0) -> tuple[pd.DataFrame, dict]:
    """Simulate, add noise, and return the CSV table and the truth (module doc).

    Parameters
    ----------
    params
        :class:`~xh_dae.parameters.ParameterSet` with the true values.
    noise
        Noise standard deviation as a fraction of each channel's RMS (0.05 = 5 %).
    seed
        Seed of the noise generator.
    rate
        Sampling rate [Hz].
    cycles
        Revolutions covered by the samples.
    phase
        Crank angle at the first sample [rad].
    bias
        Sensor offset [m/s²]: one number for every channel or ``{channel: value}``.
    channels
        Model channels to write (labels or short names).
    rod_modes, rtol, warmup, compiled
        Model settings.
    crank_angle
        Write the ``crank angle [deg]`` column.
    write_pressure
        Write the model's cylinder pressures per sample (module doc).
    start_time
        Time of the first sample, POSIX seconds (UTC): adds the ``timestamp [UTC]`` column
        (module doc).
    speed_variation, speed_period
        Relative swing F of the crank speed and its period in revolutions (module doc; 0: constant).
    keyphasor, keyphasor_angle
        Write the ``keyphasor [V]`` pulse column; crank angle of its rising edge [rad].

    Returns
    -------
    table : DataFrame
        ``time [s]``, optionally ``crank angle [deg]``, then the channels.
    truth : dict
        True parameter values, phase, bias, noise levels and the settings (``*.truth.json``).
    """
    if not noise >= 0:
        raise UsageError(f"--noise {noise} must be >= 0", "give a fraction of the RMS, e.g. 0.05")
    if not rate > 0 or not cycles > 0:
        raise UsageError("--rate and --cycles must be positive", "e.g. --rate 10000 --cycles 2")
    labels = [channel_label(c) for c in channels]
    labels = [lb for lb in labels if lb in MODEL_CHANNELS]
    omega = crank_speed(params)
    period = 2 * math.pi / omega
    n = math.ceil(cycles * period * rate - 1e-9)
    t = np.arange(n) / rate
    phase = float(phase)
    shift = np.mod(phase, 2 * math.pi) / omega
    drive = None
    if speed_variation:
        drive = SpeedProfile(float(speed_variation), float(speed_period or DEFAULT_PERIOD_REVOLUTIONS))
    sim = Simulator(params, rod_modes=rod_modes, rtol=rtol, warmup=warmup, compiled=compiled, drive=drive)
    double = bool(params["double_acting"])
    pressures = (("p_he", "p_ce") if double else ("p_he",)) if write_pressure else ()
    res = sim.simulate(params, t + shift, labels, outputs=pressures)
    clean = res.channels
    rng = np.random.default_rng(seed)
    if bias is None:
        biases = {lb: 0.0 for lb in labels}
    elif isinstance(bias, Mapping):
        biases = {lb: float(bias.get(lb, bias.get(C.name_of(lb), 0.0))) for lb in labels}
    else:
        biases = {lb: float(bias) for lb in labels}
    cols = {C.TIME: t}
    t_dae = warmup * period + shift  # DAE time of the first sample
    theta = sim.crank_angle(params, t + t_dae)  # = omega t + phase (mod 2 pi) at constant speed
    if crank_angle:
        cols[C.CRANK_ANGLE] = np.degrees(np.mod(theta, 2 * math.pi))
    pulses = None
    if keyphasor:
        cols[C.KEYPHASOR] = keyphasor_signal(theta, keyphasor_angle)
        pulses = _pulse_times(sim, params, keyphasor_angle, t_dae, t[-1] + t_dae) - t_dae
    sigma = {}
    for lb in labels:
        rms = float(np.sqrt(np.mean(clean[lb] ** 2)))
        sigma[lb] = noise * rms
        cols[lb] = clean[lb] + sigma[lb] * rng.standard_normal(n) + biases[lb]
    if write_pressure:
        cols[C.P_HEAD] = res.outputs["p_he"]
        if double:
            cols[C.P_CRANK] = res.outputs["p_ce"]
    if start_time is not None:
        cols[COLUMN] = sample_timestamps(start_time, t)
    table = pd.DataFrame(cols)
    values = {k: params[k] for k in ("subsidence", "reciprocating_mass", "crosshead_mass",
                                     "rod_youngs_modulus")}
    values["rod_bending_stiffness"] = bending_stiffness(params)
    truth = {
        "parameters": values,
        "phase_deg": math.degrees(phase),
        "bias_m_s2": biases,
        "noise_fraction": noise,
        "noise_sigma_m_s2": sigma,
        "seed": seed,
        "rate_Hz": rate,
        "cycles": cycles,
        "samples": n,
        "crank_angle_column": bool(crank_angle),
        "pressure_columns": [c for c in (C.P_HEAD, C.P_CRANK) if c in cols],
        "pressure_card": None if params.get("pressure_card") is None else params["pressure_card"].to_dict(),
        "speed_variation": None if drive is None else drive.to_dict(),
        "keyphasor": None if pulses is None else {
            "column": C.KEYPHASOR, "angle_deg": math.degrees(keyphasor_angle), "pulse_times_s": pulses,
            "speed_per_revolution_rpm": 60.0 / np.diff(pulses) if pulses.size > 1 else []},
        "model": sim.settings(),
        "parameter_set": params.to_dict(),
    }
    if start_time is not None:
        truth["timestamp"] = format_timestamp(start_time, 6)
    return table, truth


def keyphasor_signal(theta, angle: float) -> np.ndarray:
    """The keyphasor pulse [V] at crank angles ``theta`` [rad] (module doc).

    The level rises linearly over :data:`KEYPHASOR_RAMP_DEG` centred on ``angle`` + 2πk (so it
    crosses half the high level there), stays high for :data:`KEYPHASOR_WIDTH_DEG` and falls.
    """
    psi = np.mod(np.asarray(theta, dtype=float) - angle + math.pi, 2 * math.pi) - math.pi  # (-pi, pi]
    ramp, width = math.radians(KEYPHASOR_RAMP_DEG), math.radians(KEYPHASOR_WIDTH_DEG)
    up = np.clip(0.5 + psi / ramp, 0.0, 1.0)
    down = np.clip(0.5 + (width - psi) / ramp, 0.0, 1.0)
    return KEYPHASOR_VOLTS * up * down


def _pulse_times(sim, params, angle: float, t0: float, t1: float) -> np.ndarray:
    """DAE times in [t0, t1] at which the drive's θ crosses ``angle`` + 2πk."""
    drive = sim.drive if sim.drive is not None else SpeedProfile(0.0)  # F = 0: θ = ω t
    return drive.crossing_times(angle, t0, t1, crank_speed(params))
