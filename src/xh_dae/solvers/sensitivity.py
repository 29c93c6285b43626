r"""Forward parameter sensitivities of a mechanism DAE, integrated as one augmented DAE.

For parameters :math:`\theta_j` (a subset of ``p``) the sensitivities
:math:`S_x = \partial x/\partial\theta`, :math:`S_z = \partial z/\partial\theta` satisfy the
linearised DAE

.. math::

    \dot S_x = \frac{\partial\,ode}{\partial x} S_x + \frac{\partial\,ode}{\partial z} S_z
             + \frac{\partial\,ode}{\partial \theta}, \qquad
    0 = \frac{\partial\,alg}{\partial x} S_x + \frac{\partial\,alg}{\partial z} S_z
        + \frac{\partial\,alg}{\partial \theta},

which is integrated together with the DAE itself (the augmented system is again index 1).
Its initial values are the derivatives of the consistent initial values (the projection of
:meth:`MechanismDAE.initial_value_function` is differentiated), so they are consistent too and
IDAS starts from an exact derivative (``calc_ic`` is not needed: IDACalcIC failed with
``IDA_LINESEARCH_FAIL`` on these systems, which is also why CasADi's own forward sensitivities
of the integrator are not used here). Each column is scaled by the parameter's value,
:math:`\theta_j\,\partial x/\partial\theta_j`, so all columns have the magnitude of ``x`` and one
absolute tolerance fits; results are returned unscaled.

Tolerances. IDAS sees the augmented state ``[x, vec(S_x); z, vec(S_z)]`` (columns of
:math:`S` stacked parameter after parameter). ``atol`` may be a scalar, the DAE's own
per-component vector (``nx + nz`` values, e.g. the scaled tolerances of
:mod:`xh_dae.models.tolerances`), which :meth:`SensitivityDAE.expand_atol` repeats for every
sensitivity column — ``[atol_x, atol_x × k, atol_z, atol_z × k]``, right because the scaled
columns have the magnitudes of their states — or a vector for the whole augmented system.
(Passed on unexpanded, a DAE-sized vector made IDAS read past its end: IDA_CONV_FAIL at t = 0.)

The augmented DAE is an ordinary DAE Function, so it is compiled and cached on disk like the
DAE itself (:mod:`xh_dae.solvers.compile`).
"""

from __future__ import annotations

import logging
from collections.abc import Sequence
from dataclasses import dataclass, field

import casadi as ca
import numpy as np

from ..errors import ParameterError
from . import compile as _compile
from .idas import SerialMaps, call_integrator, integrator_options, make_integrator
from .mechanism_dae import DEFAULT_ATOL, DEFAULT_RTOL, MechanismDAE
from .mechanism_solution import MechanismSolution

log = logging.getLogger(__name__)


@dataclass
class Sensitivities:
    """Derivatives of the solution with respect to parameters, on the output grid.

    Attributes
    ----------
    wrt : list of str
        Parameter names (the last axis of every array).
    q, v, a : ndarray (N, n, k)
        d(coordinates, velocities, accelerations)/d(parameter).
    lam : ndarray (N, m, k)
        d(multipliers)/d(parameter).
    aux : ndarray (N, ns, k)
        d(extra states)/d(parameter).
    outputs : dict of str to ndarray (N, k)
        d(output)/d(parameter).
    """

    wrt: list[str]
    q: np.ndarray
    v: np.ndarray
    a: np.ndarray
    lam: np.ndarray
    aux: np.ndarray
    outputs: dict[str, np.ndarray] = field(default_factory=dict)


class SensitivityDAE:
    """The DAE of a :class:`MechanismDAE` augmented with its forward sensitivities.

    Parameters
    ----------
    dae
        The mechanism DAE.
    wrt
        Names of the parameters to differentiate with respect to.
    """

    def __init__(self, dae: MechanismDAE, wrt: Sequence[str]):
        names = dae.parameter_names
        unknown = [w for w in wrt if w not in names]
        if unknown or not wrt:
            raise ParameterError(f"sensitivities: unknown or no parameters {unknown or list(wrt)}",
                                 f"choose from {', '.join(names)}")
        self.dae, self.wrt = dae, list(wrt)
        self.idx = [names.index(w) for w in wrt]
        k, nx, nz, npar = len(wrt), dae.nx, dae.nz, dae.np
        x, z, p, t = dae.x, dae.z, dae.p, dae.t
        Sx, Sz = ca.SX.sym("Sx", nx, k), ca.SX.sym("Sz", nz, k)
        scale = ca.SX.sym("theta_scale", k)
        seeds = []
        for j, i in enumerate(self.idx):
            dp = ca.SX(npar, 1)
            dp[i] = scale[j]
            seeds.append(dp)
        xzp = ca.vertcat(x, z, p)

        def directional(expr):
            return ca.horzcat(*[ca.jtimes(expr, xzp, ca.vertcat(Sx[:, j], Sz[:, j], seeds[j]))
                                for j in range(k)])

        self.k = k
        x_aug = ca.vertcat(x, ca.vec(Sx))
        z_aug = ca.vertcat(z, ca.vec(Sz))
        p_aug = ca.vertcat(p, scale)
        ode = ca.vertcat(dae.ode, ca.vec(directional(dae.ode)))
        alg = ca.vertcat(dae.alg, ca.vec(directional(dae.alg)))
        u = ca.SX.sym("u", 0)
        self.dae_function = ca.Function(dae.dae_function.name() + "_sens",
                                        [t, x_aug, z_aug, p_aug, u],
                                        [ode, alg, ca.SX(0, 1), ca.SX(0, 1)],
                                        ca.dyn_in(), ca.dyn_out())
        # S_z from S_x at given (x, z): the algebraic part is linear in S_z
        Jz = ca.jacobian(dae.alg, z)
        rhs = ca.horzcat(*[ca.jtimes(dae.alg, ca.vertcat(x, p), ca.vertcat(Sx[:, j], seeds[j]))
                           for j in range(k)])
        X, Z, P, T = (ca.MX.sym(n, m) for n, m in (("x", nx), ("z", nz), ("p", npar), ("t", 1)))
        SX_, SC = ca.MX.sym("Sx", nx, k), ca.MX.sym("scale", k)
        jz, r = ca.Function("jz", [t, x, z, p, Sx, scale], [Jz, rhs])(T, X, Z, P, SX_, SC)
        self._sz = ca.Function("sz", [T, X, Z, P, SX_, SC], [-ca.solve(jz, r)])
        y = dae.output_function(t, x, z, p)
        self._dy = ca.Function("dy", [t, x, z, p, Sx, Sz, scale], [directional(y)])
        self._xdot = ca.Function("xdot_aug", [t, x_aug, z_aug, p_aug], [ode])
        self._ds0 = ca.Function("ds0", [p], [ca.jacobian(dae.model.s_init, p)[:, self.idx]])
        self._init: dict[str, ca.Function] = {}
        self._oracle: tuple[ca.Function, bool] | None = None
        self._mapped = SerialMaps()

    def _init_function(self, metric: str) -> ca.Function:
        if metric not in self._init:
            fn = self.dae.initial_value_function(metric)
            ins = [ca.MX.sym(n, fn.size1_in(i)) for i, n in enumerate(fn.name_in())]
            x0, z0 = fn(*ins)[:2]
            P = ins[4]
            Jx, Jz = ca.jacobian(x0, P), ca.jacobian(z0, P)
            self._init[metric] = ca.Function(f"init_sens_{metric}", ins,
                                             [Jx[:, self.idx], Jz[:, self.idx]])
        return self._init[metric]

    def oracle(self, compiled: bool | str = "auto") -> tuple[ca.Function, bool]:
        """The augmented DAE Function: compiled (disk cache) or interpreted."""
        if compiled is False:
            return self.dae_function, False
        if self._oracle is None:
            oracle, lib = _compile.compiled_or_interpreted(self.dae_function, compiled,
                                                           tag=self.dae_function.name()[:40])
            if lib is None:
                return oracle, False
            self._oracle = (oracle, True)
        return self._oracle

    @property
    def n_augmented(self) -> int:
        """Components of the augmented system, ``(1 + k) (nx + nz)``."""
        return (1 + self.k) * (self.dae.nx + self.dae.nz)

    def expand_atol(self, atol: float | Sequence[float]) -> float | np.ndarray:
        """Absolute tolerances of the augmented system for ``atol`` of the DAE (module doc).

        Parameters
        ----------
        atol
            A scalar (returned as it is), one value per component of the DAE's ``[x; z]``
            (``nx + nz``), or one per component of the augmented ``[x, S_x; z, S_z]``.

        Returns
        -------
        float or ndarray
            The scalar, or ``[atol_x, tile(atol_x, k), atol_z, tile(atol_z, k)]``.

        Raises
        ------
        ParameterError
            For a vector of another length, or a non-positive or non-finite entry.
        """
        if np.ndim(atol) == 0:
            return float(atol)
        a = np.asarray(atol, dtype=float).ravel()
        nx, nz, k = self.dae.nx, self.dae.nz, self.k
        if a.size == nx + nz:
            ax, az = a[:nx], a[nx:]
            a = np.concatenate([ax, np.tile(ax, k), az, np.tile(az, k)])
        elif a.size != self.n_augmented:
            raise ParameterError(
                f"sensitivities: atol has {a.size} entries; expected a scalar, {nx + nz} (the DAE's "
                f"[x; z]) or {self.n_augmented} (the augmented system with {k} sensitivity columns)",
                "pass the DAE's own per-state tolerances; they are expanded to the sensitivities")
        if not np.all(np.isfinite(a)) or np.any(a <= 0):
            raise ParameterError("sensitivities: every absolute tolerance must be positive and finite",
                                 "check the atol vector")
        return a

    def solve(self, grid: Sequence[float], q0, v0, p=None, *, t0: float | None = None,
              aux0=None, rtol: float = DEFAULT_RTOL,
              atol: float | Sequence[float] = DEFAULT_ATOL, compiled: bool | str = "auto",
              project: bool = True, fixed: Sequence[str] = (), metric: str = "mass",
              alpha: float | None = None, **options
              ) -> tuple[MechanismSolution, Sensitivities]:
        """Solve the DAE and its sensitivities (arguments as :meth:`MechanismDAE.solve`).

        ``atol`` is a scalar, the DAE's own per-component vector (expanded to the sensitivity
        columns by :meth:`expand_atol`) or a vector of the augmented system.

        Returns
        -------
        solution : MechanismSolution
        sensitivities : Sensitivities
            Unscaled derivatives with respect to :attr:`wrt`.
        """
        dae, k = self.dae, self.k
        grid, t0, pv, x0, z0, info = dae.start(grid, q0, v0, p, t0=t0, aux0=aux0, project=project,
                                               fixed=fixed, metric=metric, alpha=alpha)
        theta = pv[self.idx]
        scale = np.where(theta != 0, np.abs(theta), 1.0)
        free = np.ones(dae.n)
        for name in fixed:
            free[dae.coordinate_names.index(name)] = 0.0
        ds0 = np.asarray(self._ds0(pv), dtype=float) if aux0 is None else 0.0
        if project and dae.m:
            Jx, Jz = (np.asarray(a, dtype=float) for a in self._init_function(metric)(
                t0, x0[:dae.n], x0[dae.n:2 * dae.n], x0[2 * dae.n:], pv, free))
            Sx0 = Jx
            Sx0[2 * dae.n:] += ds0
            Sx0, Sz0 = Sx0 * scale, Jz * scale  # scaled columns: theta_j d(.)/d theta_j
        else:  # positions and velocities as given: only s0 and z0 depend on p
            Sx0 = np.zeros((dae.nx, k))
            Sx0[2 * dae.n:] += ds0
            Sx0 = Sx0 * scale
            Sz0 = np.asarray(self._sz(t0, x0, z0, pv, Sx0, scale), dtype=float)
        xa0 = np.concatenate([x0, Sx0.ravel(order="F")])
        za0 = np.concatenate([z0, Sz0.ravel(order="F")])
        pa = np.concatenate([pv, scale])
        xdot = np.asarray(self._xdot(t0, xa0, za0, pa), dtype=float).ravel()
        oracle, is_compiled = self.oracle(compiled)
        opts = integrator_options(rtol, self.expand_atol(atol), **{"calc_ic": False, "init_xdot": xdot.tolist(),
                                                 **options})
        F = make_integrator(self.dae_function.name() + "_idas", oracle, t0, grid, opts)
        res, stats = call_integrator(F, x0=xa0, z0=za0, p=pa, t0=t0,
                                     context=f"{dae.name} (sensitivities)")
        N, nx, nz = grid.size, dae.nx, dae.nz
        xf, zf = res["xf"], res["zf"]
        stats["init"] = {key: val for key, val in info.items() if key != "xdot"}
        stats["compiled"] = is_compiled
        sol = dae.solution_from_states(grid, xf[:nx], zf[:nz], pv, stats=stats)
        Sx = xf[nx:].reshape(nx, k, N, order="F")  # (nx, k, N)
        X = np.concatenate([sol.q, sol.v, sol.aux], axis=1).T
        Z = np.concatenate([sol.a, sol.lam], axis=1).T
        P = np.repeat(pv.reshape(-1, 1), N, axis=1)
        T = grid.reshape(1, -1)
        Sx_h = np.concatenate([Sx[:, :, i] for i in range(N)], axis=1)  # nx x (k N)
        SC = np.repeat(scale.reshape(-1, 1), N, axis=1)
        Sz_h = np.asarray(self._mapped(self._sz, N)(T, X, Z, P, Sx_h, SC))
        dy = np.asarray(self._mapped(self._dy, N)(T, X, Z, P, Sx_h, Sz_h, SC))
        Sx_t = Sx_h.reshape(nx, N, k)
        Sz_t = Sz_h.reshape(nz, N, k)
        Sx_t = np.transpose(Sx_t, (1, 0, 2)) / scale  # (N, nx, k), unscaled
        Sz_t = np.transpose(Sz_t, (1, 0, 2)) / scale
        n, ns = dae.n, dae.ns
        dyt = dy.reshape(dy.shape[0], N, k) / scale if dy.size else np.zeros((0, N, k))
        sens = Sensitivities(
            wrt=list(self.wrt), q=Sx_t[:, :n], v=Sx_t[:, n:2 * n], aux=Sx_t[:, 2 * n:2 * n + ns],
            a=Sz_t[:, :n], lam=Sz_t[:, n:],
            outputs={name: dyt[i] for i, name in enumerate(dae.output_names)})
        return sol, sens
