"""The quasi-static model's sweep point: jump angles, dθ/dk by AD and by FD, rod-load reversal.

The per-point counterpart of the vectorised quasi-static sweep (the same functions on one value:
:func:`~xh_dae.analysis.jumps.jump_angles`, :func:`~xh_dae.analysis.sensitivity.fd.fd_sensitivity`,
:func:`~xh_dae.physics.rodload.rod_load_sweep`), in the point-function protocol of
:mod:`~xh_dae.analysis.sensitivity.registry`; ``xh-report sensitivity --per-point`` runs it to check
the per-point path against the vectorised one.
"""

from __future__ import annotations

from ...physics.rodload import ROD_LOAD_FIELDS, rod_load_sweep
from ..jumps import jump_angles
from .fd import GRID, ROOT_XTOL, fd_sensitivity


def quasi_static_point(params, param: str = "subsidence", fd_scale: float | None = None, fd: bool = True) -> dict:
    """The quasi-static model at one sweep point, in the point-function protocol
    (:mod:`~xh_dae.analysis.sensitivity.registry`).

    Parameters
    ----------
    params
        The parameter set of this sweep point (``params[param]`` is the sweep value).
    param
        The swept parameter k (for dθ/dk).
    fd_scale
        Sweep scale S of the FD step (:func:`~xh_dae.analysis.sensitivity.ranges.sweep_scale`); default
        ``|k|`` or 1.
    fd
        Also compute the FD derivative and the rod-load reversal (off when only the root count
        is needed, e.g. while locating births and deaths).
    """
    k = float(params[param])
    j = jump_angles(params, [k], param, grid=GRID, xtol=ROOT_XTOL, with_sensitivity=fd)
    out = {"theta": j.theta, "direction": j.direction, "dtheta_dk": j.dtheta_dk, "F_n": j.F_n}
    if fd:
        scale = fd_scale if fd_scale is not None else (abs(k) or 1.0)
        out["dtheta_dk_fd"], out["fd_step"] = fd_sensitivity(params, param, j, scale)
        rl = rod_load_sweep(params, param, [k])
        out["rod_load"] = {f: (bool(rl[f][0]) if f == "meets_api618" else float(rl[f][0])) for f in ROD_LOAD_FIELDS}
    return out
