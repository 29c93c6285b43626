"""The IDAS integrator: options that work for mechanisms, one call per grid, failures as errors.

IDAS solves the semi-explicit index-1 DAE ``x' = ode(t, x, z, p)``, ``0 = alg(t, x, z, p)``
with variable-order, variable-step BDF. :func:`make_integrator` creates a CasADi integrator
that returns the whole output grid in one call; :func:`call_integrator` evaluates it and turns
a failure into :class:`~xh_dae.errors.SolverError` with the IDAS flag, the time where IDAS
stopped and a hint.

Results are read through :meth:`casadi.Function.buffer` into NumPy arrays (no intermediate
``DM``): converting the ``DM`` outputs of one revolution on a 3 600-point grid cost ≈ 10 ms,
half the integration itself. :class:`SerialMaps` keeps the Functions that evaluate a solution at
every output time in one call (the DAE's and the sensitivities' post-processing).

How the failure time is found: IDAS prints a message such as ``At t = 0.0123 and h = 1e-12,
the corrector convergence failed repeatedly`` through CasADi onto ``sys.stderr``; the call is
made with ``sys.stderr`` captured and the time is parsed from that text (the messages are
re-emitted through :mod:`logging`). Failures of the initial-condition solver happen at ``t0``.
"""

from __future__ import annotations

import contextlib
import io
import logging
import re
import time
from collections.abc import Callable, Sequence

import casadi as ca
import numpy as np

from ..errors import SolverError

log = logging.getLogger(__name__)

#: IDAS options for mechanisms (measured on the Simeon flexible slider crank and a rigid slider
#: crank, see benchmarks/): sparse direct LU (``csparse``: 1.4x faster than the default ``qr``);
#: algebraic variables (accelerations, multipliers) excluded from the error test — with them in
#: it, Baumgarte terms made the step size collapse (10x more steps, 10^3x at alpha = 100) — and
#: recomputed exactly from ``alg = 0`` at the output times instead of being interpolated. With
#: that, the default BDF order 5 was 1.6-2x cheaper than order 4 at equal accuracy.
DEFAULT_OPTIONS: dict = {
    "linear_solver": "csparse",
    "suppress_algebraic": True,
    "max_num_steps": 200_000,
}

HINTS = {
    "IDA_TOO_MUCH_WORK": "the step size collapsed or the interval is long: raise max_num_steps, "
                         "loosen rtol, or reduce stiff terms (contact stiffness, Baumgarte gain)",
    "IDA_TOO_MUCH_ACC": "the tolerances cannot be met in double precision: loosen rtol/atol",
    "IDA_ERR_FAIL": "the error test failed repeatedly, typically at a discontinuity or a very "
                    "stiff force: smooth non-smooth terms (tanh instead of sign), reduce contact "
                    "stiffness, or loosen rtol",
    "IDA_CONV_FAIL": "Newton's method failed repeatedly: check the initial values, reduce contact "
                     "stiffness or the Baumgarte gain, or tighten rtol",
    "IDA_LSETUP_FAIL": "the iteration matrix could not be factorised: the mass matrix or the "
                       "constraint Jacobian is singular (dead centre, redundant constraint)",
    "IDA_LSOLVE_FAIL": "the linear solve failed: the mass matrix or the constraint Jacobian is "
                       "singular (dead centre, redundant constraint)",
    "IDA_RES_FAIL": "the residual could not be evaluated (NaN or Inf): check the model for "
                    "sqrt/log of negative numbers or division by zero at this state",
    "IDA_REP_RES_ERR": "the residual returned NaN/Inf repeatedly: check the model for "
                       "sqrt/log of negative numbers or division by zero at this state",
    "IDA_FIRST_RES_FAIL": "the residual is NaN/Inf at the initial point: check the initial values "
                          "and parameter values",
    "IDA_LINESEARCH_FAIL": "no consistent initial values were found: check the initial positions "
                           "and velocities and the parameter values",
    "IDA_NO_RECOVERY": "the initial-condition solver could not recover from a residual error: "
                       "check the initial values",
    "IDA_CONSTR_FAIL": "an inequality constraint on the solution could not be met",
    "IDA_ILL_INPUT": "IDAS rejected its input: check tolerances, grid and initial values",
}
_INIT_FLAGS = {"IDA_LINESEARCH_FAIL", "IDA_NO_RECOVERY", "IDA_FIRST_RES_FAIL", "IDA_BAD_EWT"}
_FLAG_RE = re.compile(r"\b(IDA_[A-Z_]+)\b")
_TIME_RE = re.compile(r"\bt\s*=\s*([-+]?(?:\d+\.?\d*|\.\d+)(?:[eE][-+]?\d+)?)")


def integrator_options(rtol: float = 1e-8, atol: float | Sequence[float] = 1e-10,
                       **overrides) -> dict:
    """IDAS options: :data:`DEFAULT_OPTIONS` with the tolerances and any overrides.

    Parameters
    ----------
    rtol
        Relative tolerance.
    atol
        Absolute tolerance, a scalar or one value per component of ``[x; z]``.
    **overrides
        Any IDAS option of :func:`casadi.integrator` (e.g. ``max_step_size``).
    """
    opts = dict(DEFAULT_OPTIONS)
    opts["reltol"] = float(rtol)
    if np.ndim(atol) == 0:
        opts["abstol"] = float(atol)
    else:
        opts["abstolv"] = [float(a) for a in atol]
    opts.update(overrides)
    return opts


def make_integrator(name: str, dae, t0: float, grid: Sequence[float], options: dict):
    """Create the IDAS integrator returning the solution at every time of ``grid``.

    Parameters
    ----------
    name
        Name of the CasADi Function.
    dae
        Dict ``{"t", "x", "z", "p", "ode", "alg"}`` of SX expressions, or a Function with the
        inputs of :func:`casadi.dyn_in` and outputs of :func:`casadi.dyn_out` (e.g. compiled).
    t0
        Initial time.
    grid
        Increasing output times >= ``t0``; a time equal to ``t0`` returns the initial values.
    options
        IDAS options, see :func:`integrator_options`.

    Returns
    -------
    casadi.Function
        ``(x0, z0, p) -> (xf: nx x N, zf: nz x N)``.
    """
    return ca.integrator(name, "idas", dae, float(t0), [float(t) for t in grid], options)


def evaluate(F: ca.Function, args: dict, outputs: Sequence[str], with_stats: bool = False):
    """Evaluate ``F`` on NumPy inputs, writing the requested outputs straight into NumPy arrays.

    Uses :meth:`casadi.Function.buffer` (no ``DM`` conversion). Inputs not in ``args`` are
    zero; outputs not requested are not computed. Dense inputs and outputs only (the
    integrator's are); a sparse one falls back to the ordinary call.

    Parameters
    ----------
    F
        The Function.
    args
        Values by input name (array-likes, reshaped in column-major order).
    outputs
        Names of the outputs to return.
    with_stats
        Also return the statistics of the evaluation (``Function.stats`` of the memory used).

    Returns
    -------
    dict of str to ndarray
        Each output with its shape ``(size1, size2)``; with ``with_stats``, a tuple
        ``(outputs, stats)``.

    Raises
    ------
    RuntimeError
        As the ordinary call does (e.g. an IDAS failure).
    """
    if not all(F.sparsity_out(F.index_out(n)).is_dense() for n in outputs) or not all(
            F.sparsity_in(F.index_in(n)).is_dense() for n in args):
        res = F.call({k: ca.DM(np.asarray(v, dtype=float)) for k, v in args.items()})
        res = {n: np.asarray(res[n].full()) for n in outputs}
        return (res, F.stats()) if with_stats else res
    buf, trigger = F.buffer()
    keep = []  # the buffers must outlive the call
    for name, value in args.items():
        i = F.index_in(name)
        a = np.ascontiguousarray(np.asarray(value, dtype=float).ravel(order="F"))
        if a.size != F.nnz_in(i):
            raise ValueError(f"input {name!r} of {F.name()} needs {F.nnz_in(i)} values, "
                             f"got {a.size}")
        if a.size:
            keep.append(a)
            buf.set_arg(i, memoryview(a))
    out = {}
    for name in outputs:
        j = F.index_out(name)
        o = np.zeros(F.nnz_out(j))
        if o.size:
            buf.set_res(j, memoryview(o))
        out[name] = (o, F.size1_out(j), F.size2_out(j))
    trigger()
    res = {name: o.reshape(n2, n1).T for name, (o, n1, n2) in out.items()}
    return (res, buf.stats()) if with_stats else res


class SerialMaps:
    """Functions mapped over the columns of an output grid, each built once.

    ``maps(fn, n)`` is ``fn.map(n, "serial")``, kept for the next call: a solution's
    post-processing evaluates one Function at every output time in one call, and a fit solves on
    the same grid again and again. The key is the Function's name, its class and ``n``, because a
    compiled Function and its interpreted original share a name.
    """

    def __init__(self):
        self._maps: dict[tuple[str, str, int], ca.Function] = {}

    def __call__(self, fn: ca.Function, n: int) -> ca.Function:
        key = (fn.name(), fn.class_name(), n)
        if key not in self._maps:
            self._maps[key] = fn.map(n, "serial")
        return self._maps[key]


def parse_failure(text: str) -> tuple[str | None, float | None]:
    """The IDAS flag and the last time mentioned in an error message/captured output."""
    flags = _FLAG_RE.findall(text)
    flag = None
    for f in reversed(flags):  # the flag IDASolve returned comes last
        if f not in ("IDA_SUCCESS",):
            flag = f
            break
    times = _TIME_RE.findall(text)
    when = float(times[-1]) if times else None
    return flag, when


def call_integrator(F: ca.Function, *, x0, z0, p, t0: float,
                    crank_angle_deg: Callable[[float], float] | None = None,
                    context: str = "IDAS") -> tuple[dict, dict]:
    """Evaluate the integrator ``F``; raise :class:`SolverError` on failure.

    Parameters
    ----------
    F
        Integrator from :func:`make_integrator`.
    x0, z0, p
        Initial differential and algebraic states and parameter vector.
    t0
        Initial time (the failure time of initial-condition failures).
    crank_angle_deg
        Optional map time -> crank angle in degrees, put into the error.
    context
        Prefix of the error message (e.g. the model name).

    Returns
    -------
    result, stats
        ``{"xf": ndarray nx x N, "zf": ndarray nz x N}`` and IDAS statistics (steps, residual
        evaluations, ..., ``wall_s``).
    """
    cap = io.StringIO()
    t_start = time.perf_counter()
    try:
        with contextlib.redirect_stderr(cap):
            res, fstats = evaluate(F, {"x0": x0, "z0": z0, "p": p}, ("xf", "zf"),
                                   with_stats=True)
    except RuntimeError as exc:
        captured = cap.getvalue()
        if captured.strip():
            log.debug("IDAS output before the failure:\n%s", captured.strip())
        raise failure_error(str(exc), captured, t0, crank_angle_deg, context) from None
    wall = time.perf_counter() - t_start
    captured = cap.getvalue().strip()
    if captured:
        for line in dict.fromkeys(captured.splitlines()):  # de-duplicated, in order
            log.warning("IDAS: %s", line.strip())
    stats = {k: v for k, v in fstats.items()
             if isinstance(v, int | float) and not isinstance(v, bool)}
    stats["wall_s"] = wall
    return res, stats


def failure_error(message: str, captured: str, t0: float,
                  crank_angle_deg: Callable[[float], float] | None = None,
                  context: str = "IDAS") -> SolverError:
    """Build the :class:`SolverError` for a failed IDAS call from its message and output."""
    flag, _ = parse_failure(message)
    flag2, when = parse_failure(captured)
    flag = flag or flag2
    if flag in _INIT_FLAGS or "IDACalcIC" in captured or "calc_ic" in message.lower():
        when = t0 if when is None else when
    if flag is None and "nan" in (message + captured).lower():
        flag = "IDA_RES_FAIL"
    hint = HINTS.get(flag, "check the initial values and parameters, or loosen rtol")
    if "nan detected" in captured.lower() and flag not in ("IDA_RES_FAIL", "IDA_REP_RES_ERR",
                                                            "IDA_FIRST_RES_FAIL"):
        hint = (f"the model returned NaN/Inf near this time (sqrt/log of a negative number, "
                f"division by zero?); otherwise: {hint}")
    detail = f" ({flag})" if flag else ""
    angle = None
    if when is not None and crank_angle_deg is not None:
        with contextlib.suppress(Exception):
            angle = float(crank_angle_deg(when))
    last = [ln.strip() for ln in captured.splitlines() if ln.strip()]
    if last:
        log.info("IDAS said: %s", last[-1][:300])
    return SolverError(f"{context}: IDAS failed{detail}", hint, time=when,
                       crank_angle_deg=angle, flag=flag)
