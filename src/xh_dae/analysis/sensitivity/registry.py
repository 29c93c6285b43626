"""The point functions of the per-point sweep, by model name.

A per-point sweep (``per_point=True``, and the only way for models that are not vectorised, such
as the DAE) calls a picklable **point function** ``point(params) -> dict`` once per sweep value
through :class:`xh_dae.parallel.PointRunner` — serially, on a local Dask cluster or on an existing
one. A point function returns (arrays of equal length, one entry per jump of the revolution):

``theta``        jump angles [rad] in [0, 2π)
``direction``    +1 up-jump (F_n from + to −), −1 down-jump
``dtheta_dk``    dθ/dk by AD [rad per SI unit of k]
``dtheta_dk_fd`` dθ/dk by central FD (optional; the point function owns its model)
``fd_step``      the FD step [SI unit of k] (optional)
``F_n``          residual at the root [N] (optional)
``rod_load``     :meth:`~xh_dae.physics.rodload.RodLoadReversal.to_dict` (optional)

and, for models whose jumps can be near a switch the FD cannot straddle (optional, the DAE):

``near_switch``       per jump: leave it out of the AD-vs-FD target (shown as ``near switch``)
``switch_reason``     per jump: why (a sentence)
``switch_signature``  the event sequence of the point (a string); neighbouring points whose
                      signatures differ are flagged too
                      (:func:`~xh_dae.analysis.sensitivity.assemble.flag_neighbour_switches`)
``fd_resolution``     per jump: the smallest derivative the FD resolves [rad per unit of k];
                      the relative difference is taken against at least that over the target
``info``              a dict of solver statistics, kept per point
                      (:attr:`~xh_dae.analysis.sensitivity.data.SensitivityData.point_info`)

With ``fd=False`` a point function returns only ``theta`` and ``direction`` (and may return
``switch_signature``): the root count, used while locating births and deaths.

Registered (:data:`POINT_MODELS`): ``"quasi-static"``,
:func:`~xh_dae.analysis.sensitivity.quasi_static_point.quasi_static_point` (used by ``--per-point``
to check the path), and ``"dae"``, :func:`~xh_dae.analysis.sensitivity.dae_point.dae_point`
(options ``guide``, ``rod_modes``, ``cycles``, ``points_per_rev``, ``rtol``, ``atol``).
"""

from __future__ import annotations

import functools
from collections.abc import Callable

from ...errors import UsageError
from .dae_point import AD_FD_TARGET as DAE_AD_FD_TARGET
from .dae_point import check_options as check_dae_options
from .dae_point import dae_point
from .fd import AD_FD_TARGET
from .quasi_static_point import quasi_static_point
from .ranges import PYTHON_NAMES, ArgumentNames

#: model name -> point function ``(params, param, fd_scale, fd, **options) -> dict``
POINT_MODELS: dict[str, Callable] = {
    "quasi-static": quasi_static_point,
    "dae": dae_point,
}
#: model name -> check of its options (raises UsageError), for models that take options
OPTION_CHECKS: dict[str, Callable] = {"dae": check_dae_options}
#: the model names (``--model``)
MODELS = tuple(POINT_MODELS)


def ad_fd_target(model: str) -> float:
    """The acceptance threshold of the AD-vs-FD relative difference of ``model``'s sweep.

    1e-5 for the quasi-static model (roots to 1e-14 rad); 1e-3 for point models whose angles carry
    integration noise (the DAE, away from switches).
    """
    return AD_FD_TARGET if model == "quasi-static" else DAE_AD_FD_TARGET


def check_model(model: str, options: dict | None = None, names: ArgumentNames = PYTHON_NAMES) -> None:
    """Raise :class:`~xh_dae.errors.UsageError` for an unknown model or options it would reject.

    Checked before a sweep starts, so that bad options fail at once, not at every point.
    """
    if model not in POINT_MODELS:
        raise UsageError(f"{names.given(names.model, model)}: unknown model", "use one of: " + ", ".join(POINT_MODELS))
    check = OPTION_CHECKS.get(model)
    if check is not None:
        check(**dict(options or {}), names=names)


def point_function(model: str, param: str, fd_scale: float, fd: bool = True, **options) -> Callable:
    """The picklable point function ``point(params) -> dict`` of ``model`` for sweeping ``param``.

    Parameters
    ----------
    fd_scale
        Sweep scale S of the FD step (:func:`~xh_dae.analysis.sensitivity.ranges.sweep_scale`).
    fd
        Also the derivatives (``False``: the root count only).
    options
        Model options passed on to the point function (the DAE's ``guide``, ``rod_modes``, ...).

    Raises
    ------
    UsageError
        Unknown model.
    """
    check_model(model)
    return functools.partial(POINT_MODELS[model], param=param, fd_scale=fd_scale, fd=fd, **options)
