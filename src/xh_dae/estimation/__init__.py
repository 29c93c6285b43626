"""Parameter estimation from crosshead accelerations (``xh-fit``), PyBOP-style pipeline.

``Dataset`` (:mod:`.dataset`) → fitted parameters (:mod:`.parameters`) → ``Problem``
(:mod:`.problem`: model + data + weighted residual, Jacobians) → ``Optimiser``
(:mod:`.optimiser`, with the robust initialisation of :mod:`.initialise`) → ``FitResult``
(:mod:`.result`: estimates, standard errors, 95 % intervals, correlations, identifiability).
Synthetic data with known truth: :mod:`.synth`. One call does it all::

    from xh_dae.estimation import fit, load_dataset
    from xh_dae.parameters import load_parameter_set

    params = load_parameter_set("default")
    data = load_dataset("accel.csv", period=60 / params["speed_rpm"])
    result = fit(data, params)            # subsidence, reciprocating_mass, rod_bending_stiffness
    print(result)
"""

from __future__ import annotations

import math

import numpy as np

from ..physics.kinematics import crank_speed
from .dataset import Dataset, load_dataset
from .initialise import Initialiser, InitOptions
from .optimiser import Optimiser, OptimiserOptions
from .measured import measured_parameters
from .parameters import (CONTACT_NUISANCE, DEFAULT_FIT, DERIVED, GAIN_SIGMA, GAIN_SIGMA_RANGE, MODEL_NUISANCE,
                         FitParameter, ParameterVector, contact_bounds, parse_fit_names)
from .problem import Problem, noise_level
from .result import FitResult
from .simulate import Simulator
from .synth import synthesize

__all__ = ["CONTACT_NUISANCE", "DEFAULT_FIT", "DERIVED", "GAIN_SIGMA", "GAIN_SIGMA_RANGE", "MODEL_NUISANCE",
           "Dataset", "FitParameter", "FitResult", "InitOptions", "Initialiser",
           "Optimiser", "OptimiserOptions", "ParameterVector", "Problem", "Simulator", "fit",
           "load_dataset", "noise_level", "synthesize"]


def fit(data: Dataset, params, names=None, *, bounds=None, bias: bool = True, gain: bool = True,
        gain_sigma: float | None = GAIN_SIGMA, contact=MODEL_NUISANCE, rod_modes: int = 4, rtol: float = 1e-8,
        warmup: int = 1,
        linear_solver: str | None = "qr", compiled="auto", options: OptimiserOptions | None = None,
        progress=None, revolutions=None, start_revolution: int | None = None) -> FitResult:
    """Fit ``names`` (default :data:`DEFAULT_FIT`) to ``data`` starting from ``params``.

    Nuisance parameters fitted beside them: a phase offset when ``data`` has no crank-angle
    column; a sensor bias (``bias``) and gain (``gain``) per channel — every accelerometer has
    an offset and a sensitivity known to a few per cent, so the gains carry a Gaussian prior
    around 1 of standard deviation ``gain_sigma`` (:data:`~xh_dae.estimation.parameters.GAIN_SIGMA`;
    ``None`` leaves them free); and the model parameters ``contact``
    (:data:`~xh_dae.estimation.parameters.MODEL_NUISANCE`: restitution, guide clearance and contact stiffness,
    never known for a real machine, and the crosshead's vertical mass, which the parameter set
    ties to the reciprocating mass; ``()`` holds them at the parameter set's values). Only the
    window of ``revolutions`` revolutions from revolution ``start_revolution`` (counted from 0)
    is fitted, :meth:`Dataset.window` (default
    :data:`~xh_dae.estimation.dataset.DEFAULT_REVOLUTIONS`, a shorter record whole). With a
    keyphasor the model is driven by the measured crank angle (its ``speed_rpm`` the window's mean),
    with measured pressure columns on the window's pressure card (:func:`~xh_dae.estimation.measured.measured_parameters`). See
    :class:`~xh_dae.estimation.optimiser.Optimiser`.
    """
    data = data.window(2 * math.pi / crank_speed(params), revolutions, start_revolution)
    params = measured_parameters(data, params)  # a keyphasor's speed, measured pressures
    names = parse_fit_names(names)
    contact = [n for n in (contact or ()) if n not in names]
    bounds = dict(bounds or {})
    for n in contact:
        if n not in bounds and n not in params.bounds:
            bounds[n] = contact_bounds(n, params)
    phase = data.crank_angle is None
    scales = {c: float(np.sqrt(np.mean(v ** 2))) for c, v in data.channels.items()}
    pvec = ParameterVector(params, names + contact, bounds=bounds, phase=phase,
                           biases=list(data.channels) if bias else (), bias_scales=scales,
                           gains=list(data.channels) if gain else (), contact=contact, gain_sigma=gain_sigma)
    opts = options or OptimiserOptions()
    drive = None
    if data.keyphasor is not None:  # the model turns as the keyphasor measured (keyphasor module)
        period = 2 * math.pi / crank_speed(params)
        drive = data.keyphasor.drive(float(data.time[0]) - (warmup + 4) * period, float(data.time[-1]))
    sim = Simulator(params, rod_modes=rod_modes, rtol=rtol, warmup=warmup, linear_solver=linear_solver,
                    compiled=compiled, drive=drive)
    problem = Problem(data, pvec, sim, jacobian=opts.jacobian, fd_step=opts.fd_step, workers=opts.workers)
    return Optimiser(opts).run(problem, progress=progress)
