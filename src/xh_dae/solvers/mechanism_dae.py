r"""The semi-explicit index-1 DAE of a constrained mechanism, and how it is solved with IDAS.

With :math:`x = (q, v, s)` differential and :math:`z = (a, \lambda)` algebraic,

.. math::

    \dot q = v, \qquad \dot v = a, \qquad \dot s = r(q, v, a, \lambda, s, t, p),

    0 = M(q)\,a + G(q)^\mathsf{T}\lambda - f(q, v, s, t, p),

    0 = \ddot g + 2\alpha\,\dot g + \alpha^2 g
      = G a + \gamma + 2\alpha (G v + g_t) + \alpha^2 g,

where :math:`G = \partial g/\partial q`, :math:`\dot g = G v + g_t` and
:math:`\gamma = \partial \dot g/\partial q\, v + \partial \dot g/\partial t` (so that
:math:`\ddot g = G a + \gamma`). The algebraic Jacobian
:math:`\begin{bmatrix} M & G^\mathsf{T} \\ G & 0 \end{bmatrix}` is regular when :math:`M` is
positive definite and :math:`G` has full row rank, so the DAE has index 1. The last line is
Baumgarte's stabilisation (``drift="baumgarte"``, rate :math:`\alpha` in 1/s, a critically damped
constraint error :math:`\epsilon = g` with :math:`\ddot\epsilon + 2\alpha\dot\epsilon +
\alpha^2\epsilon = 0`); ``drift="none"`` uses :math:`\ddot g = 0`, whose position and velocity
drift grow with time.

Consistent initial values: :math:`q_0` is projected onto :math:`g(q, t_0) = 0` by Gauss–Newton
steps of minimal change in the metric :math:`W` (the mass matrix by default, i.e. minimal
kinetic-energy change, or the identity),
:math:`\Delta q = -W^{-1}G^\mathsf{T}(G W^{-1} G^\mathsf{T})^{-1} g`; :math:`v_0` is projected
onto :math:`G v + g_t = 0` in the same metric (for the mass metric this is the velocity jump an
impulsive constraint force would cause); then :math:`(a_0, \lambda_0)` solve the algebraic
equations (Newton's method, exact in one step when the forces do not depend on ``a`` or
:math:`\lambda`). The projection is a CasADi Function, so sensitivities through it are exact.
"""

from __future__ import annotations

import hashlib
import logging
from collections.abc import Callable, Sequence
from typing import NamedTuple

import casadi as ca
import numpy as np

from ..errors import ParameterError, SolverError
from . import compile as _compile
from .idas import SerialMaps, call_integrator, evaluate, integrator_options, make_integrator
from .assembled import Assembled, named_vector, parameter_vector, point_problems
from .mechanism_solution import MechanismSolution

log = logging.getLogger(__name__)

DRIFT_METHODS = ("baumgarte", "none")
#: Baumgarte rate (1/s) used when none is given. Measured (benchmarks/bench_drift.py, rigid
#: slider crank, 50 revolutions at 496 rpm): max|g| = 1.3e-8 m at rtol 1e-8 and 2.6e-10 m at
#: rtol 1e-10 (none: 4e-5 / 1e-6 m), at the cost of alpha = 0; alpha = 500 halves the drift
#: again but made a pendulum at rtol 1e-8 2x (alpha = 2000: 14x) more expensive once
#: alpha * h > 1. Change it per solve with ``solve(alpha=...)``.
DEFAULT_ALPHA = 100.0
DEFAULT_RTOL = 1e-8
DEFAULT_ATOL = 1e-10
_NEWTON_STEPS = 6
_MAX_INTEGRATORS = 32


class Start(NamedTuple):
    """The start of a solve (:meth:`MechanismDAE.start`)."""

    grid: np.ndarray  #: output times, checked
    t0: float  #: initial time
    p: np.ndarray  #: parameter vector, as :meth:`MechanismDAE.parameter_vector`
    x0: np.ndarray  #: consistent differential states (q, v, s)
    z0: np.ndarray  #: consistent algebraic states (a, lambda)
    info: dict  #: as :meth:`MechanismDAE.consistent_initial_values` returns it


def _cname(name: str) -> str:
    s = "".join(c if c.isalnum() else "_" for c in name)
    return ("m_" + s if not s[:1].isalpha() else s)[:48]


class MechanismDAE:
    """The index-1 DAE of a :class:`~xh_dae.solvers.mechanism.Mechanism` (see module docstring).

    Built by :meth:`Mechanism.build`; holds the CasADi Functions and caches integrators (per
    output grid, tolerances and options) and compiled code (per derivative level).

    Attributes
    ----------
    dae_function : casadi.Function
        ``(t, x, z, p, u) -> (ode, alg, quad, zero)``, the IDAS oracle.
    constraint_function : casadi.Function
        ``(t, q, v, p) -> (g, gdot)``, the position and velocity constraint residuals.
    output_function : casadi.Function
        ``(t, x, z, p) -> y``, the named outputs.
    nx, nz : int
        Numbers of differential and algebraic states.
    """

    def __init__(self, model: Assembled, drift: str = "baumgarte", alpha: float | None = None):
        if drift not in DRIFT_METHODS:
            raise ParameterError(f"unknown drift control {drift!r}",
                                 f"choose one of {', '.join(DRIFT_METHODS)}")
        A = self.model = model
        self.name = A.name
        self.drift = drift
        self.alpha = float(DEFAULT_ALPHA if alpha is None else alpha)
        if drift == "baumgarte" and not self.alpha > 0:
            raise ParameterError(f"Baumgarte rate alpha must be > 0, got {alpha}",
                                 "pass alpha in 1/s, e.g. 10-100, or drift='none'")
        self.n, self.m, self.ns = A.q.numel(), A.g.numel(), A.s.numel()
        t, q, v, a, lam = A.t, A.q, A.v, A.a, A.lam
        G = ca.jacobian(A.g, q)
        gdot = ca.jtimes(A.g, q, v) + ca.jacobian(A.g, t)
        gddot = ca.jtimes(gdot, q, v) + ca.jtimes(gdot, v, a) + ca.jacobian(gdot, t)
        if drift == "baumgarte":
            # alpha is a hidden last parameter: changed at solve time without rebuilding
            alpha_sym = ca.SX.sym("baumgarte_alpha")
            con = gddot + 2.0 * alpha_sym * gdot + alpha_sym**2 * A.g
            self.p = ca.vertcat(A.p, alpha_sym)
        else:
            con = gddot
            self.p = A.p
        dyn = ca.mtimes(A.M, a) + ca.mtimes(G.T, lam) - A.f
        self.x = ca.vertcat(q, v, A.s)
        self.z = ca.vertcat(a, lam)
        self.t = t
        self.ode = ca.vertcat(v, a, A.s_rhs)
        self.alg = ca.vertcat(dyn, con)
        self.nx, self.nz, self.np = self.x.numel(), self.z.numel(), self.p.numel()
        u = ca.SX.sym("u", 0)
        self.dae_function = ca.Function(
            _cname(A.name) + "_dae", [t, self.x, self.z, self.p, u],
            [self.ode, self.alg, ca.SX(0, 1), ca.SX(0, 1)], ca.dyn_in(), ca.dyn_out())
        self.constraint_function = ca.Function("constraints", [t, q, v, self.p],
                                               [A.g, gdot], ["t", "q", "v", "p"],
                                               ["g", "gdot"])
        self.output_function = ca.Function("outputs", [t, self.x, self.z, self.p],
                                           [A.outputs], ["t", "x", "z", "p"], ["y"])
        self._kin = ca.Function("kin", [t, q, self.p], [A.g, G, ca.jacobian(A.g, t), A.M])
        self._algz = ca.Function("algz", [t, self.x, self.z, self.p],
                                 [self.alg, ca.jacobian(self.alg, self.z)])
        self._point = ca.Function("point", [t, q, self.p], [A.M, A.g, G])
        X, Z, P, T = (ca.MX.sym(k, n) for k, n in (("x", self.nx), ("z", self.nz),
                                                    ("p", self.np), ("t", 1)))
        Zn = Z
        for _ in range(2):
            r, J = self._algz(T, X, Zn, P)
            Zn = Zn - ca.solve(J, r)
        #: ``(t, x, z, p) -> z``: two Newton steps on ``alg = 0`` for ``z`` at given ``x``
        self.algebraic_function = ca.Function("zsolve", [T, X, Z, P], [Zn],
                                              ["t", "x", "z_guess", "p"], ["z"])
        # output post-processing (see _solution): the residual and Jacobian of alg in z, and the
        # constraint residuals and named outputs, as SX Functions compiled with the oracle
        Kz = ca.jacobian(self.alg, self.z)
        #: True if alg is affine in z (one Newton step is exact)
        self.alg_affine_in_z = not ca.depends_on(Kz, self.z)
        cn = _cname(A.name)
        self._post_alg = ca.Function(f"{cn}_post_alg", [t, self.x, self.z, self.p],
                                     [ca.densify(self.alg), ca.densify(Kz)], ["t", "x", "z", "p"],
                                     ["r", "K"])
        self._post_out = ca.Function(f"{cn}_post_out", [t, self.x, self.z, self.p],
                                     [ca.densify(A.g), ca.densify(gdot), ca.densify(A.outputs)],
                                     ["t", "x", "z", "p"],
                                     ["g", "gdot", "y"])
        # dz/dt from the algebraic equations (algebraic_rates): an MX Function, so that the
        # nz x nz system is solved numerically (CasADi's QR) at each point, not symbolically
        parts = ca.Function(f"{cn}_rate_parts", [t, self.x, self.z, self.p],
                            [Kz, ca.jacobian(self.alg, t) + ca.jtimes(self.alg, self.x, self.ode)])
        Kr, rr = parts(T, X, Z, P)
        self._post_rate = ca.Function(f"{cn}_post_rate", [T, X, Z, P], [-ca.solve(Kr, rr)],
                                      ["t", "x", "z", "p"], ["zdot"])
        self._s_init = ca.Function("s_init", [self.p], [A.s_init])
        self._xdot = ca.Function("xdot", [t, self.x, self.z, self.p], [self.ode])
        for fn in (self.dae_function, self.constraint_function, self.output_function):
            assert not fn.has_free(), f"free symbols in {fn.name()}"
        self._init_functions: dict[str, ca.Function] = {}
        self._oracles: dict[str, tuple[ca.Function, bool]] = {}
        self._post: dict[str, ca.Function] = {}
        self._integrators: dict[tuple, tuple[ca.Function, bool]] = {}
        self._mapped = SerialMaps()
        self.libraries: dict[str, _compile.CompiledLibrary] = {}

    # ------------------------------------------------------------------ names
    @property
    def coordinate_names(self) -> list[str]:
        return self.model.coordinate_names

    @property
    def constraint_names(self) -> list[str]:
        return self.model.constraint_names

    @property
    def state_names(self) -> list[str]:
        return self.model.state_names

    @property
    def parameter_names(self) -> list[str]:
        return self.model.parameter_names

    @property
    def output_names(self) -> list[str]:
        return self.model.output_names

    def parameter_vector(self, values=None, alpha: float | None = None) -> np.ndarray:
        """The parameter vector the DAE Functions take.

        Parameters
        ----------
        values
            Mapping by parameter name (defaults fill in), or a sequence in declaration order, or
            an already complete vector (returned as is).
        alpha
            Baumgarte rate (1/s) appended as the last entry when ``drift="baumgarte"``;
            default: the value given to ``build``.
        """
        if isinstance(values, np.ndarray) and values.size == self.np and alpha is None:
            return values.astype(float).ravel()
        pv = parameter_vector(self.model, values)
        if self.drift == "baumgarte":
            alpha = self.alpha if alpha is None else float(alpha)
            if not alpha >= 0:
                raise ParameterError(f"Baumgarte rate alpha must be >= 0, got {alpha}",
                                     "pass alpha in 1/s")
            pv = np.append(pv, alpha)
        return pv

    # ------------------------------------------------------------------ initial values
    def initial_value_function(self, metric: str = "mass") -> ca.Function:
        r"""CasADi Function projecting guesses onto consistent initial values.

        ``(t0, q_guess, v_guess, s0, p, free) -> (x0, z0, g, gdot, alg)`` with
        ``free`` a 0/1 vector (1: the coordinate may move). Runs a fixed number of Gauss–Newton
        steps (call again with the result if ``g`` is not yet small); differentiable, so
        sensitivities with respect to ``p`` include the change of the initial values.

        Parameters
        ----------
        metric
            ``"mass"`` (minimal change in the kinetic-energy metric :math:`M`) or
            ``"euclidean"``.
        """
        if metric in self._init_functions:
            return self._init_functions[metric]
        if metric not in ("mass", "euclidean"):
            raise ParameterError(f"unknown projection metric {metric!r}",
                                 "choose 'mass' or 'euclidean'")
        n, m = self.n, self.m
        T0, Q, V = ca.MX.sym("t0"), ca.MX.sym("q", n), ca.MX.sym("v", n)
        S, P, D = ca.MX.sym("s", self.ns), ca.MX.sym("p", self.np), ca.MX.sym("free", n)
        Dm = ca.diag(D)
        q, v = Q, V
        if m:
            def step_matrix(qk):
                g, G, gt, M = self._kin(T0, qk, P)
                # mass metric regularised by GᵀG: equal to M on the motions the constraints allow,
                # invertible even where M is singular (massless bodies whose motion the
                # constraints fix, e.g. a driven crank or a massless conrod)
                W0 = M + ca.mtimes(G.T, G) if metric == "mass" else ca.MX.eye(n)
                W = ca.mtimes([Dm, W0, Dm]) + ca.diag(1 - D)
                GD = ca.mtimes(G, Dm)
                WiGT = ca.solve(W, GD.T)
                # a constraint on fixed coordinates only cannot be corrected: keep its row
                # out of the solve (identity row) instead of making the matrix singular
                idle = ca.if_else(ca.sum2(GD * GD) == 0, 1, 0)
                C = ca.mtimes(GD, WiGT) + ca.diag(idle)
                return g, G, gt, ca.mtimes(Dm, WiGT), C

            for _ in range(_NEWTON_STEPS):
                g, _G, _gt, B, C = step_matrix(q)
                q = q - ca.mtimes(B, ca.solve(C, g))
            g, G, gt, B, C = step_matrix(q)
            v = V - ca.mtimes(B, ca.solve(C, ca.mtimes(G, V) + gt))
        x = ca.vertcat(q, v, S)
        z = ca.MX.zeros(self.nz)
        for _ in range(2):
            r, J = self._algz(T0, x, z, P)
            z = z - ca.solve(J, r)
        r, _ = self._algz(T0, x, z, P)
        g, gd = self.constraint_function(T0, q, v, P)
        fn = ca.Function(f"init_{metric}", [T0, Q, V, S, P, D], [x, z, g, gd, r],
                         ["t0", "q", "v", "s", "p", "free"], ["x0", "z0", "g", "gdot", "alg"])
        self._init_functions[metric] = fn
        return fn

    def consistent_initial_values(self, q0, v0, p=None, *, t0: float = 0.0, aux0=None,
                                  project: bool = True, fixed: Sequence[str] = (),
                                  metric: str = "mass") -> tuple[np.ndarray, np.ndarray, dict]:
        """Consistent ``x0 = (q, v, s)`` and ``z0 = (a, lambda)`` near the given guesses.

        Parameters
        ----------
        q0, v0
            Position and velocity guesses (sequences or mappings by coordinate name).
        p
            Parameter values (mapping by name; defaults fill in).
        t0
            Initial time.
        aux0
            Initial extra states (mapping by name or sequence); default: their declared values.
        project
            Project ``q0`` and ``v0`` onto the constraints (default). With ``False`` they are
            used as given and only ``z0`` is computed.
        fixed
            Coordinates the projection must not move (e.g. a prescribed crank angle).
        metric
            ``"mass"`` or ``"euclidean"``, see :meth:`initial_value_function`.

        Returns
        -------
        x0, z0 : ndarray
        info : dict
            ``xdot`` (the consistent derivative of ``x0``), ``dq``, ``dv`` (largest change),
            ``g``, ``gdot``, ``alg`` (remaining residuals).

        Raises
        ------
        SolverError
            If no consistent position is found near ``q0``.
        """
        names = self.coordinate_names
        qg = named_vector(q0, names, "q0")
        vg = named_vector(v0, names, "v0")
        pv = self.parameter_vector(p)
        s0 = self.aux_vector(aux0, pv)
        free = np.ones(self.n)
        for name in fixed:
            if name not in names:
                raise ParameterError(f"unknown coordinate {name!r} in fixed",
                                     f"coordinates: {', '.join(names)}")
            free[names.index(name)] = 0.0
        M, g, G = (np.asarray(a, dtype=float) for a in self._point(t0, qg, pv))
        if project:
            problems = point_problems(M, G, g, self.constraint_names)
            if problems:
                raise SolverError(f"{self.name}: no consistent initial values: "
                                  + "; ".join(problems), "check q0 and the parameter values",
                                  time=t0)
        if project and self.m and not free.any():
            raise ParameterError("all coordinates are fixed: the initial values cannot be "
                                 "projected onto the constraints",
                                 "leave at least the dependent coordinates free")
        if project and self.m:
            fn = self.initial_value_function(metric)
            q, v = qg, vg
            scale = max(1.0, float(np.max(np.abs(qg))))
            for _ in range(8):
                x, z, g, gd, r = (np.asarray(a, dtype=float).ravel()
                                  for a in fn(t0, q, v, s0, pv, free))
                q, v = x[:self.n], x[self.n:2 * self.n]
                if not np.all(np.isfinite(x)) or np.max(np.abs(g)) <= 1e-13 * scale:
                    break
        else:
            x = np.concatenate([qg, vg, s0])
            z = np.asarray(self.algebraic_function(t0, x, np.zeros(self.nz), pv),
                           dtype=float).ravel()
            r = np.asarray(self._algz(t0, x, z, pv)[0], dtype=float).ravel()
            g, gd = (np.asarray(a, dtype=float).ravel()
                     for a in self.constraint_function(t0, qg, vg, pv))
            q, v = qg, vg
            scale = max(1.0, float(np.max(np.abs(qg))))
        if not np.all(np.isfinite(np.concatenate([x, z]))):
            raise SolverError(f"{self.name}: the initial-value projection produced NaN",
                              "check q0, v0 and the parameter values", time=t0)
        gmax = float(np.max(np.abs(g))) if self.m else 0.0
        if project and gmax > 1e-8 * scale:
            worst = self.constraint_names[int(np.argmax(np.abs(g)))]
            raise SolverError(f"{self.name}: no consistent initial position near q0 "
                              f"(|g| = {gmax:.3g} for constraint {worst!r})",
                              "start closer to a position that satisfies the constraints",
                              time=t0)
        xdot = np.asarray(self._xdot(t0, x, z, pv), dtype=float).ravel()
        info = {"xdot": xdot, "dq": float(np.max(np.abs(q - qg))),
                "dv": float(np.max(np.abs(v - vg))),
                "g": gmax, "gdot": float(np.max(np.abs(gd))) if self.m else 0.0,
                "alg": float(np.max(np.abs(r))) if r.size else 0.0}
        log.debug("%s: consistent initial values: max |dq| = %.3g, max |dv| = %.3g, "
                  "|g| = %.3g, |gdot| = %.3g", self.name, info["dq"], info["dv"], info["g"],
                  info["gdot"])
        return x, z, info

    def aux_vector(self, aux0, pv: np.ndarray) -> np.ndarray:
        """Initial extra states: ``aux0`` (mapping or sequence) or the declared initial values."""
        if aux0 is None:
            return np.asarray(self._s_init(pv), dtype=float).ravel()
        return named_vector(aux0, self.state_names, "aux0")

    # ------------------------------------------------------------------ integrators
    def oracle(self, compiled: bool | str = "auto", sensitivities: bool = False
               ) -> tuple[ca.Function, bool]:
        """The DAE Function IDAS evaluates: compiled (cached on disk) or interpreted.

        Parameters
        ----------
        compiled
            ``"auto"`` (compile if a C compiler exists), ``True`` (compile; falls back with a
            warning if impossible) or ``False`` (interpreted CasADi virtual machine).
        sensitivities
            Include the derivatives forward sensitivities need (compiles a larger library).

        Returns
        -------
        oracle : casadi.Function
        is_compiled : bool
        """
        level = "sensitivities" if sensitivities else "simulation"
        if compiled not in (True, False, "auto"):
            raise ParameterError(f"compiled must be True, False or 'auto', got {compiled!r}",
                                 "pass compiled=True, False or 'auto'")
        if compiled is False:
            return self.dae_function, False
        if level not in self._oracles:
            oracle, lib = _compile.compiled_or_interpreted(
                self.dae_function, compiled, level, tag=_cname(self.name),
                extra=(self._post_alg, self._post_out, self._post_rate))
            if lib is None:  # no compiler / failed: do not cache, a later call may succeed
                return oracle, False
            self.libraries[level] = lib
            self._oracles[level] = (oracle, True)
            if not self._post:
                try:
                    self._post = {"alg": lib.load(self._post_alg.name()),
                                  "out": lib.load(self._post_out.name()),
                                  "rate": lib.load(self._post_rate.name())}
                except RuntimeError as exc:  # pragma: no cover - loader problems
                    log.warning("%s: compiled output functions unavailable (%s)", self.name,
                                str(exc).splitlines()[0][:200])
        return self._oracles[level]

    def integrator(self, grid: Sequence[float], *, t0: float | None = None,
                   rtol: float = DEFAULT_RTOL, atol: float | Sequence[float] = DEFAULT_ATOL,
                   compiled: bool | str = "auto", sensitivities: bool = False,
                   **options) -> ca.Function:
        """The IDAS integrator for output ``grid`` (built once per settings, then cached).

        For use in larger CasADi graphs; :meth:`solve` does the bookkeeping (consistent values,
        failure mapping, exact ``z`` at the outputs) for you. IDACalcIC (``calc_ic``, IDAS's
        default) failed with ``IDA_LINESEARCH_FAIL`` on consistent mechanism values (always with
        ``drift="none"``, and with tight ``atol``), so pass ``calc_ic=False`` with
        ``init_xdot=info["xdot"]`` from :meth:`consistent_initial_values`, as :meth:`solve`
        does. CasADi's own forward sensitivities of this integrator (``sensitivities=True``,
        then ``jacobian``) need IDACalcIC on the augmented system and failed the same way on the
        Simeon benchmark; use :class:`~xh_dae.solvers.sensitivity.SensitivityDAE` instead.

        Parameters
        ----------
        grid
            Increasing output times (s).
        t0
            Initial time; default ``grid[0]``.
        rtol, atol
            IDAS tolerances (``atol`` scalar or one per component of ``[x; z]``).
        compiled, sensitivities
            See :meth:`oracle`.
        **options
            Further IDAS options (override :data:`~xh_dae.solvers.idas.DEFAULT_OPTIONS`).

        Returns
        -------
        casadi.Function
            ``(x0, z0, p) -> (xf: nx x N, zf: nz x N)``.
        """
        return self._integrator(grid, t0, rtol, atol, compiled, sensitivities, options)[0]

    def _integrator(self, grid, t0, rtol, atol, compiled, sensitivities, options
                    ) -> tuple[ca.Function, bool]:
        grid = check_grid(grid, t0)
        t0 = float(grid[0]) if t0 is None else float(t0)
        oracle, is_compiled = self.oracle(compiled, sensitivities)
        opts = integrator_options(rtol, atol, **options)
        key = (t0, hashlib.sha1(grid.tobytes()).hexdigest(), grid.size, is_compiled,
               sensitivities, repr(sorted(opts.items())))
        if key not in self._integrators:
            if len(self._integrators) >= _MAX_INTEGRATORS:  # forget the oldest
                self._integrators.pop(next(iter(self._integrators)))
            F = make_integrator(f"{_cname(self.name)}_idas", oracle, t0, grid, opts)
            self._integrators[key] = (F, is_compiled)
        return self._integrators[key]

    # ------------------------------------------------------------------ solve
    def start(self, grid: Sequence[float], q0, v0, p=None, *, t0: float | None = None, aux0=None,
              project: bool = True, fixed: Sequence[str] = (), metric: str = "mass",
              alpha: float | None = None) -> Start:
        """Where a solve starts: the checked grid, ``t0``, the parameter vector and consistent
        initial values (arguments as :meth:`solve`).

        One implementation for :meth:`solve` and
        :meth:`~xh_dae.solvers.sensitivity.SensitivityDAE.solve`, so that a solution and its
        sensitivities start from the same point.
        """
        grid = check_grid(grid, t0)
        t0 = float(grid[0]) if t0 is None else float(t0)
        pv = self.parameter_vector(p, alpha)
        x0, z0, info = self.consistent_initial_values(q0, v0, pv, t0=t0, aux0=aux0,
                                                      project=project, fixed=fixed,
                                                      metric=metric)
        return Start(grid, t0, pv, x0, z0, info)

    def solve(self, grid: Sequence[float], q0, v0, p=None, *, t0: float | None = None,
              aux0=None, rtol: float = DEFAULT_RTOL,
              atol: float | Sequence[float] = DEFAULT_ATOL, compiled: bool | str = "auto",
              project: bool = True, fixed: Sequence[str] = (), metric: str = "mass",
              alpha: float | None = None,
              crank_angle_deg: Callable[[float], float] | None = None,
              **options) -> MechanismSolution:
        """Integrate from consistent initial values and return the solution on ``grid``.

        Parameters
        ----------
        grid
            Increasing output times (s); ``grid[0]`` may equal ``t0``.
        q0, v0
            Initial positions and velocities (guesses; projected, see
            :meth:`consistent_initial_values`).
        p
            Parameter values by name (defaults fill in). A new ``p`` reuses the compiled code,
            not necessarily the integrator: the consistent initial derivative is an IDAS option
            (``init_xdot``), so a ``p`` that changes it builds a new integrator (no compilation).
        t0
            Initial time; default ``grid[0]``.
        aux0
            Initial values of extra states.
        rtol, atol, compiled, **options
            See :meth:`integrator`.
        project, fixed, metric
            See :meth:`consistent_initial_values`.
        alpha
            Baumgarte rate (1/s) for this solve (default: the value given to ``build``).
        crank_angle_deg
            Map time -> crank angle (deg) put into a :class:`SolverError`, for messages.

        Returns
        -------
        MechanismSolution

        Raises
        ------
        SolverError
            With ``time``, ``flag`` and a hint when IDAS fails.
        """
        grid, t0, pv, x0, z0, info = self.start(grid, q0, v0, p, t0=t0, aux0=aux0, project=project,
                                                fixed=fixed, metric=metric, alpha=alpha)
        # IDACalcIC failed on consistent values (IDA_LINESEARCH_FAIL, e.g. with drift="none"),
        # so start IDAS from the exact consistent derivative instead.
        if not options.get("calc_ic", False) and "init_xdot" not in options:
            options = {**options, "calc_ic": False, "init_xdot": info["xdot"].tolist()}
        F, is_compiled = self._integrator(grid, t0, rtol, atol, compiled, False, options)
        try:
            res, stats = call_integrator(F, x0=x0, z0=z0, p=pv, t0=t0,
                                         crank_angle_deg=crank_angle_deg, context=self.name)
        except SolverError as err:
            if err.time is None:
                err = self._locate_failure(err, grid, t0, x0, z0, pv, rtol, atol, compiled,
                                           crank_angle_deg, options)
            raise err from None
        stats["init"] = {k: v for k, v in info.items() if k != "xdot"}
        stats["compiled"] = is_compiled
        if self.drift == "baumgarte":
            stats["baumgarte_alpha"] = float(pv[-1])
        return self._solution(grid, res["xf"], res["zf"], pv, stats, compiled=is_compiled)

    def solution_from_states(self, grid: Sequence[float], xf, zf=None, p=None, *,
                             stats: dict | None = None,
                             compiled: bool | None = None) -> MechanismSolution:
        """The solution on ``grid`` from differential states computed by any integrator.

        ``z`` is solved from ``alg(x, z) = 0`` at every output time (as :meth:`solve` does),
        then the constraint residuals and named outputs are evaluated — for comparing other
        integrators (e.g. SciPy on the state-space form) output by output.

        Parameters
        ----------
        grid
            Output times (N).
        xf
            Differential states ``x = (q, v, s)``, shape ``(nx, N)``.
        zf
            Guesses of ``z`` (shape ``(nz, N)``); default zero (exact in one step when
            :attr:`alg_affine_in_z`).
        p
            Parameter values (mapping, sequence or full vector as :meth:`parameter_vector`).
        stats
            Statistics to attach.
        compiled
            Use the compiled output Functions (default: if the DAE has been compiled).

        Returns
        -------
        MechanismSolution
        """
        grid = check_grid(grid)
        xf = np.asarray(xf, dtype=float).reshape(self.nx, grid.size)
        zf = np.zeros((self.nz, grid.size)) if zf is None else np.asarray(zf, dtype=float)
        return self._solution(grid, xf, zf.reshape(self.nz, grid.size),
                              self.parameter_vector(p), dict(stats or {}), compiled=compiled)

    def _post_function(self, which: str, compiled: bool | None) -> ca.Function:
        """Post-processing Function ``which`` ("alg", "out", "rate"): compiled if available and wanted."""
        if compiled is not False and which in self._post:
            return self._post[which]
        return {"alg": self._post_alg, "out": self._post_out, "rate": self._post_rate}[which]

    def algebraic_rates(self, grid, xf, zf, pv, compiled: bool | None = None) -> np.ndarray:
        r"""Time derivatives of the algebraic states at the output times, ``(nz, N)``.

        From the algebraic equations :math:`0 = g(t, x, z, p)` of the index-1 DAE:
        :math:`\partial g/\partial z\,\dot z = -(\partial g/\partial t + \partial g/\partial x\,\dot x)`
        with :math:`\dot x` from the ODE part, solved at every point (exact, no differencing).

        Parameters
        ----------
        grid
            Output times (N).
        xf, zf
            Differential and algebraic states there, ``(nx, N)`` and ``(nz, N)`` (a solution's
            ``q, v, aux`` and ``a, lam`` transposed and stacked).
        pv
            Full parameter vector (:meth:`parameter_vector`).
        compiled
            Use the compiled Function (default: if the DAE has been compiled).
        """
        grid = np.asarray(grid, dtype=float)
        N = grid.size
        P = np.repeat(np.asarray(pv, dtype=float).reshape(-1, 1), N, axis=1)
        fn = self._mapped(self._post_function("rate", compiled), N)
        return evaluate(fn, {"t": grid.reshape(1, -1), "x": xf, "z": zf, "p": P}, ("zdot",))["zdot"]

    def _exact_z(self, T, xf, zf, P, compiled: bool | None) -> np.ndarray:
        """``z`` solving ``alg(x, z) = 0`` at every output time (Newton from IDAS's ``zf``).

        One step when ``alg`` is affine in ``z`` (exact), else two, as
        :attr:`algebraic_function`. The ``nz × nz`` systems are solved batched in NumPy.
        """
        N, nz = T.shape[1], self.nz
        if nz == 0:
            return zf
        fn = self._mapped(self._post_function("alg", compiled), N)
        z = np.array(zf, dtype=float)
        for _ in range(1 if self.alg_affine_in_z else 2):
            out = evaluate(fn, {"t": T, "x": xf, "z": z, "p": P}, ("r", "K"))
            K = out["K"].reshape(nz, N, nz).transpose(1, 0, 2)
            try:
                dz = np.linalg.solve(K, out["r"].T[:, :, None])[:, :, 0]
            except np.linalg.LinAlgError:  # a singular point: CasADi's QR gives NaN there
                return np.asarray(self._mapped(self.algebraic_function, N)(T, xf, zf, P))
            z = z - dz.T
        return z

    def _solution(self, grid, xf, zf, pv, stats, compiled: bool | None = None
                  ) -> MechanismSolution:
        """Arrays on the output grid; ``z`` re-solved exactly, constraints and outputs evaluated.

        ``compiled``: use the compiled post-processing Functions (``None``: if available).
        """
        n, ns, N = self.n, self.ns, grid.size
        P = np.repeat(pv.reshape(-1, 1), N, axis=1)
        T = grid.reshape(1, -1)
        xf = np.asarray(xf, dtype=float)
        # IDAS interpolates z between steps (and with suppress_algebraic does not control its
        # error): solve alg(x, z) = 0 for z at the output times instead.
        zf = self._exact_z(T, xf, np.asarray(zf, dtype=float), P, compiled)
        q, v, s = xf[:n], xf[n:2 * n], xf[2 * n:2 * n + ns]
        a, lam = zf[:n], zf[n:]
        post = evaluate(self._mapped(self._post_function("out", compiled), N),
                        {"t": T, "x": xf, "z": zf, "p": P}, ("g", "gdot", "y"))
        g, gd, y = post["g"], post["gdot"], post["y"]
        return MechanismSolution(
            t=grid.copy(), q=q.T.copy(), v=v.T.copy(), a=a.T.copy(), lam=lam.T.copy(),
            aux=s.T.copy(), outputs={k: y[i].copy() for i, k in enumerate(self.output_names)},
            g=g.T.copy(), gdot=gd.T.copy(), coordinate_names=list(self.coordinate_names),
            constraint_names=list(self.constraint_names), state_names=list(self.state_names),
            parameters=dict(zip(self.parameter_names, pv.tolist())), stats=stats)

    def _locate_failure(self, err: SolverError, grid, t0, x0, z0, pv, rtol, atol, compiled,
                        crank_angle_deg, options) -> SolverError:
        """Find the failure time by integrating chunk by chunk (when IDAS did not print it)."""
        edges = np.unique(np.linspace(0, grid.size - 1, min(17, grid.size)).astype(int))
        x, z, start = x0, z0, t0
        oracle, _ = self.oracle(compiled)
        for k in edges:
            sub = grid[(grid > start) & (grid <= grid[k])]
            if sub.size == 0:
                continue
            xdot = np.asarray(self._xdot(start, x, z, pv), dtype=float).ravel()
            opts = integrator_options(rtol, atol, **{**options, "calc_ic": False,
                                                     "init_xdot": xdot.tolist()})
            F = make_integrator("locate", oracle, start, sub, opts)
            try:
                res, _ = call_integrator(F, x0=x, z0=z, p=pv, t0=start, context=self.name)
            except SolverError as e2:
                when = e2.time if e2.time is not None else start
                angle = crank_angle_deg(when) if crank_angle_deg else None
                return SolverError(err.message, err.hint, time=when, crank_angle_deg=angle,
                                   flag=err.flag or e2.flag)
            x, z, start = res["xf"][:, -1], res["zf"][:, -1], float(sub[-1])
        return err


def check_grid(grid: Sequence[float], t0: float | None = None) -> np.ndarray:
    """The output grid as a float array; raises :class:`ParameterError` if unusable."""
    g = np.asarray(grid, dtype=float).ravel()
    if g.size == 0 or not np.all(np.isfinite(g)):
        raise ParameterError("the output grid must be a non-empty array of finite times",
                             "pass e.g. numpy.linspace(t0, t1, N)")
    if g.size > 1 and not np.all(np.diff(g) > 0):
        raise ParameterError("the output grid must be strictly increasing",
                             "sort the times and remove duplicates")
    if t0 is not None and g[0] < t0:
        raise ParameterError(f"the output grid starts at {g[0]} before t0 = {t0}",
                             "start the grid at or after t0")
    return g

