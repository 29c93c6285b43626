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

from .dataset import Dataset, load_dataset
from .initialise import Initialiser, InitOptions
from .optimiser import Optimiser, OptimiserOptions
from .parameters import DEFAULT_FIT, DERIVED, FitParameter, ParameterVector
from .problem import Problem, noise_level
from .result import FitResult
from .simulate import Simulator
from .synth import synthesize

__all__ = ["DEFAULT_FIT", "DERIVED", "Dataset", "FitParameter", "FitResult", "InitOptions", "Initialiser",
           "Optimiser", "OptimiserOptions", "ParameterVector", "Problem", "Simulator", "fit",
           "load_dataset", "noise_level", "synthesize"]


def fit(data: Dataset, params, names=None, *, bounds=None, bias: bool = False, rod_modes: int = 4,
        rtol: float = 1e-8, warmup: int = 1, linear_solver: str | None = "qr", compiled="auto",
        options: OptimiserOptions | None = None, progress=None, revolutions=None,
        start_revolution: int = 0) -> FitResult:
    """Fit ``names`` (default :data:`DEFAULT_FIT`) to ``data`` starting from ``params``.

    A phase offset is estimated when ``data`` has no crank-angle column; a sensor bias per
    channel with ``bias=True``. Only the window of ``revolutions`` revolutions from revolution
    ``start_revolution`` (counted from 0) is fitted, :meth:`Dataset.window` (default
    :data:`~xh_dae.estimation.dataset.DEFAULT_REVOLUTIONS`, a shorter record whole).
    See :class:`~xh_dae.estimation.optimiser.Optimiser`.
    """
    import math

    from ..physics.kinematics import crank_speed
    from .parameters import parse_fit_names

    names = parse_fit_names(names)
    data = data.window(2 * math.pi / crank_speed(params), revolutions, start_revolution)
    phase = data.crank_angle is None
    import numpy as np

    scales = {c: float(np.sqrt(np.mean(v ** 2))) for c, v in data.channels.items()}
    pvec = ParameterVector(params, names, bounds=bounds, phase=phase,
                           biases=list(data.channels) if bias else (), bias_scales=scales)
    opts = options or OptimiserOptions()
    sim = Simulator(params, rod_modes=rod_modes, rtol=rtol, warmup=warmup, linear_solver=linear_solver,
                    compiled=compiled)
    problem = Problem(data, pvec, sim, jacobian=opts.jacobian, fd_step=opts.fd_step, workers=opts.workers)
    return Optimiser(opts).run(problem, progress=progress)
