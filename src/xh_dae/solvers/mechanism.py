r"""Declare a constrained mechanism: coordinates, masses, forces, joints, parameters, outputs.

A :class:`Mechanism` collects, as CasADi SX expressions,

* generalized coordinates :math:`q \in \mathbb{R}^n` with velocities :math:`v = \dot q` and
  accelerations :math:`a = \dot v`;
* a mass matrix :math:`M(q, t, p)` (:math:`n \times n`, symmetric positive definite);
* generalized forces :math:`f(q, v, s, t, p)` (:math:`n`; all velocity-dependent terms, e.g.
  centrifugal and Coriolis terms, go here);
* named holonomic constraints :math:`g_j(q, t, p) = 0`, :math:`j = 1..m`, whose Lagrange
  multipliers :math:`\lambda_j` are the joint and guide reaction forces;
* named scalar parameters :math:`p` whose values are given at solve time;
* optional extra first-order states :math:`\dot s = r(q, v, a, \lambda, s, t, p)` (energy
  quadratures, contact memory, ...);
* named outputs :math:`y(q, v, a, \lambda, s, t, p)` evaluated on the output grid.

The equations of motion are

.. math::

    M(q)\,a + G(q)^\mathsf{T}\lambda = f(q, v, t), \qquad g(q, t) = 0, \qquad
    G = \partial g / \partial q ,

:meth:`Mechanism.build` turns them into a semi-explicit index-1 DAE
(:class:`~xh_dae.solvers.mechanism_dae.MechanismDAE`). :func:`lagrange_equations` forms
:math:`M` and the velocity-dependent forces from a kinetic energy :math:`T(q, v)` and a potential
:math:`U(q)`.
"""

from __future__ import annotations

import logging
from collections.abc import Mapping

import casadi as ca
import numpy as np

from ..errors import ParameterError
from .assembled import Assembled, named_vector, parameter_vector, point_problems
from .mechanism_dae import MechanismDAE

log = logging.getLogger(__name__)


def lagrange_equations(T, q, v, U=0.0, t=None):
    r"""Mass matrix and generalized forces from Lagrange's equations.

    For :math:`L = T(q, v, t) - U(q, t)` Lagrange's equations
    :math:`\frac{d}{dt}\frac{\partial T}{\partial v} - \frac{\partial T}{\partial q}
    + \frac{\partial U}{\partial q} = 0` read :math:`M a = f` with

    .. math::

        M = \frac{\partial^2 T}{\partial v^2}, \qquad
        f = -\frac{\partial (\partial T/\partial v)}{\partial q}\,v
            - \frac{\partial (\partial T/\partial v)}{\partial t}
            + \frac{\partial T}{\partial q} - \frac{\partial U}{\partial q},

    which for :math:`T = \tfrac12 v^\mathsf{T} M(q) v` is
    :math:`f = -\frac{\partial (M v)}{\partial q} v + \frac{\partial T}{\partial q}
    - \frac{\partial U}{\partial q}` (Coriolis, centrifugal and conservative forces).

    Parameters
    ----------
    T
        Kinetic energy, a scalar SX expression, at most quadratic in ``v``.
    q, v
        Coordinate and velocity symbols (SX column vectors of equal length).
    U
        Potential energy (scalar SX expression or number).
    t
        Time symbol, if ``T`` depends explicitly on time (rheonomic terms).

    Returns
    -------
    M : casadi.SX
        :math:`n \times n` mass matrix.
    f : casadi.SX
        :math:`n` generalized forces (velocity-dependent and conservative).

    Raises
    ------
    ParameterError
        If ``T`` is not scalar or not quadratic in ``v`` (then ``M`` would depend on ``v``).
    """
    T = ca.SX(T)
    if T.numel() != 1:
        raise ParameterError(f"kinetic energy must be a scalar, got shape {T.shape}",
                             "pass the total kinetic energy T as one expression")
    momentum = ca.gradient(T, v)
    M = ca.jacobian(momentum, v)
    if ca.depends_on(M, v):
        raise ParameterError("kinetic energy is not quadratic in the velocities: its Hessian "
                             "with respect to v depends on v",
                             "write T = 1/2 v^T M(q) v (+ terms linear in v)")
    f = ca.gradient(T, q) - ca.jtimes(momentum, q, v)
    if t is not None:
        f -= ca.jacobian(momentum, t)
    U = ca.SX(U)
    if not U.is_zero():
        f -= ca.gradient(U, q)
    return M, f


class Mechanism:
    r"""A constrained mechanism declared symbolically (see the module docstring for the model).

    Parameters
    ----------
    name
        Name of the model (used in messages and for the compiled code).

    Examples
    --------
    A pendulum in Cartesian coordinates with a length parameter:

    >>> import numpy as np
    >>> mech = Mechanism("pendulum")
    >>> L, m, g0 = mech.add_parameters(L=1.0, m=1.0, g=9.81)
    >>> q, v, a = mech.add_coordinates("x", "y")
    >>> mech.add_mass_matrix(m * ca.SX.eye(2))
    >>> mech.add_force(-m * g0, coordinate="y")
    >>> tension = mech.add_constraint("rod", (ca.sumsqr(q) - L**2) / (2 * L))
    >>> mech.add_output("energy", 0.5 * m * ca.sumsqr(v) + m * g0 * q[1])
    >>> dae = mech.build()
    >>> sol = dae.solve(np.linspace(0, 1, 11), [0.6, -0.8], [0, 0], {"L": 1.0}, compiled=False)
    >>> round(float(sol.multiplier("rod")[0]), 6)  # tension at rest: m g cos(theta)
    7.848
    """

    def __init__(self, name: str = "mechanism"):
        self.name = str(name)
        #: time symbol
        self.t = ca.SX.sym("t")
        self._coords: list[str] = []
        self._q: list[ca.SX] = []
        self._v: list[ca.SX] = []
        self._a: list[ca.SX] = []
        self._params: dict[str, ca.SX] = {}
        self._defaults: dict[str, float | None] = {}
        self._units: dict[str, str | None] = {}
        self._mass: list[ca.SX] = []
        self._forces: list[tuple[int | None, ca.SX]] = []
        self._constraints: list[tuple[str, ca.SX]] = []
        self._lam: list[ca.SX] = []
        self._states: list[str] = []
        self._s: list[ca.SX] = []
        self._s_rhs: dict[str, ca.SX] = {}
        self._s_init: dict[str, ca.SX] = {}
        self._outputs: dict[str, ca.SX] = {}

    # ------------------------------------------------------------------ declarations
    def _check_new_name(self, name: str, kind: str) -> str:
        name = str(name)
        if not name:
            raise ParameterError(f"empty {kind} name", "give every declaration a name")
        taken = {**{c: "coordinate" for c in self._coords},
                 **{p: "parameter" for p in self._params},
                 **{c: "constraint" for c, _ in self._constraints},
                 **{s: "state" for s in self._states},
                 **{o: "output" for o in self._outputs}}
        if name in taken:
            raise ParameterError(f"{kind} name {name!r} is already used by a {taken[name]}",
                                 "choose a unique name")
        return name

    def add_coordinate(self, name: str) -> tuple[ca.SX, ca.SX, ca.SX]:
        """Declare one coordinate; returns its position, velocity and acceleration symbols."""
        return self.add_coordinates(name)

    def add_coordinates(self, *names: str) -> tuple[ca.SX, ca.SX, ca.SX]:
        """Declare generalized coordinates.

        Parameters
        ----------
        *names
            One name per coordinate, e.g. ``"phi [rad]"``, ``"x [m]"``.

        Returns
        -------
        q, v, a : casadi.SX
            Column vectors of the new coordinates, their velocities and accelerations (index
            them: ``q[0]``; CasADi matrices are not iterable).
        """
        if len(names) == 1 and not isinstance(names[0], str):
            names = tuple(names[0])
        q, v, a = [], [], []
        for n in names:
            n = self._check_new_name(n, "coordinate")
            self._coords.append(n)
            q.append(ca.SX.sym(n))
            v.append(ca.SX.sym(f"v_{n}"))
            a.append(ca.SX.sym(f"a_{n}"))
        self._q += q
        self._v += v
        self._a += a
        return ca.vertcat(*q), ca.vertcat(*v), ca.vertcat(*a)

    def add_parameter(self, name: str, default: float | None = None,
                      unit: str | None = None) -> ca.SX:
        """Declare a named scalar parameter whose value is supplied at solve time.

        Parameters
        ----------
        name
            Parameter name (the key of the values dict given to ``solve``).
        default
            Value used when the caller supplies none (``None``: the value is required).
        unit
            Unit, for documentation and tables.

        Returns
        -------
        casadi.SX
            The parameter symbol.
        """
        name = self._check_new_name(name, "parameter")
        sym = ca.SX.sym(name)
        self._params[name] = sym
        self._defaults[name] = None if default is None else float(default)
        self._units[name] = unit
        return sym

    def add_parameters(self, *names: str, **defaults: float) -> list[ca.SX]:
        """Declare several parameters: names without defaults, or ``name=default`` pairs.

        Returns
        -------
        list of casadi.SX
            The symbols, positional names first, then keyword names in order.
        """
        syms = [self.add_parameter(n) for n in names]
        syms += [self.add_parameter(n, d) for n, d in defaults.items()]
        return syms

    def parameter(self, name: str) -> ca.SX:
        """The symbol of parameter ``name``."""
        try:
            return self._params[name]
        except KeyError:
            raise ParameterError(f"unknown parameter {name!r}",
                                 f"declared parameters: {', '.join(self._params) or 'none'}")\
                from None

    def coordinate(self, name: str) -> tuple[ca.SX, ca.SX, ca.SX]:
        """Position, velocity and acceleration symbols of coordinate ``name``."""
        if name not in self._coords:
            raise ParameterError(f"unknown coordinate {name!r}",
                                 f"declared coordinates: {', '.join(self._coords) or 'none'}")
        i = self._coords.index(name)
        return self._q[i], self._v[i], self._a[i]

    def multiplier(self, name: str) -> ca.SX:
        """Lagrange multiplier (reaction force) symbol of constraint ``name``."""
        names = [c for c, _ in self._constraints]
        if name not in names:
            raise ParameterError(f"unknown constraint {name!r}",
                                 f"declared constraints: {', '.join(names) or 'none'}")
        return self._lam[names.index(name)]

    def add_mass_matrix(self, M) -> None:
        """Add a contribution :math:`M(q, t, p)` (n x n) to the mass matrix (contributions sum)."""
        self._mass.append(ca.SX(M))

    def add_force(self, f, coordinate: str | None = None) -> None:
        r"""Add generalized forces :math:`f(q, v, s, t, p)` (contributions sum).

        Parameters
        ----------
        f
            An n-vector, or a scalar when ``coordinate`` is given.
        coordinate
            Add the scalar ``f`` to this coordinate's equation only.
        """
        idx = None
        if coordinate is not None:
            self.coordinate(coordinate)
            idx = self._coords.index(coordinate)
        self._forces.append((idx, ca.SX(f)))

    def add_lagrangian(self, T, U=0.0) -> None:
        """Add the mass matrix and forces of kinetic energy ``T`` and potential ``U``.

        See :func:`lagrange_equations`; declare all coordinates first.
        """
        M, f = lagrange_equations(T, self.q, self.v, U, self.t)
        self.add_mass_matrix(M)
        self.add_force(f)

    def add_constraint(self, name: str, g) -> ca.SX:
        """Add the holonomic constraint :math:`g(q, t, p) = 0` named ``name``.

        The sign and scaling of ``g`` fix those of the multiplier: the constraint force on the
        coordinates is :math:`-G^\\mathsf{T}\\lambda`, so with ``g`` in metres along a guide
        normal, :math:`\\lambda` is the reaction force in newtons.

        Returns
        -------
        casadi.SX
            The multiplier symbol (usable in outputs and extra-state right-hand sides).
        """
        name = self._check_new_name(name, "constraint")
        g = ca.SX(g)
        if g.numel() != 1:
            raise ParameterError(f"constraint {name!r} must be a scalar, got shape {g.shape}",
                                 "add one named constraint per scalar equation")
        self._constraints.append((name, g))
        lam = ca.SX.sym(f"lambda_{name}")
        self._lam.append(lam)
        return lam

    def add_state(self, name: str, rhs=None, initial=0.0) -> ca.SX:
        r"""Add an extra first-order state :math:`\dot s = r(q, v, a, \lambda, s, t, p)`.

        Parameters
        ----------
        name
            State name.
        rhs
            Right-hand side; may be given later with :meth:`set_state_rhs` (e.g. when it
            depends on the state itself).
        initial
            Initial value (number or expression of the parameters); overridable at solve time.

        Returns
        -------
        casadi.SX
            The state symbol.
        """
        name = self._check_new_name(name, "state")
        sym = ca.SX.sym(name)
        self._states.append(name)
        self._s.append(sym)
        self._s_init[name] = ca.SX(initial)
        if rhs is not None:
            self.set_state_rhs(name, rhs)
        return sym

    def set_state_rhs(self, name: str, rhs) -> None:
        """Set the right-hand side of extra state ``name``."""
        if name not in self._states:
            raise ParameterError(f"unknown state {name!r}",
                                 f"declared states: {', '.join(self._states) or 'none'}")
        self._s_rhs[name] = ca.SX(rhs)

    def add_output(self, name: str, expr) -> None:
        """Add a named scalar output :math:`y(q, v, a, \\lambda, s, t, p)` for the output grid."""
        name = self._check_new_name(name, "output")
        expr = ca.SX(expr)
        if expr.numel() != 1:
            raise ParameterError(f"output {name!r} must be a scalar, got shape {expr.shape}",
                                 "add one named output per scalar")
        self._outputs[name] = expr

    # ------------------------------------------------------------------ views
    @property
    def q(self) -> ca.SX:
        """All coordinates (column vector)."""
        return ca.vertcat(*self._q)

    @property
    def v(self) -> ca.SX:
        """All velocities."""
        return ca.vertcat(*self._v)

    @property
    def a(self) -> ca.SX:
        """All accelerations."""
        return ca.vertcat(*self._a)

    @property
    def lam(self) -> ca.SX:
        """All multipliers, in constraint order."""
        return ca.vertcat(*self._lam)

    @property
    def p(self) -> ca.SX:
        """All parameters, in declaration order."""
        return ca.vertcat(*self._params.values())

    @property
    def s(self) -> ca.SX:
        """All extra states."""
        return ca.vertcat(*self._s)

    @property
    def coordinate_names(self) -> list[str]:
        return list(self._coords)

    @property
    def constraint_names(self) -> list[str]:
        return [c for c, _ in self._constraints]

    @property
    def parameter_names(self) -> list[str]:
        return list(self._params)

    @property
    def parameter_defaults(self) -> dict[str, float | None]:
        return dict(self._defaults)

    # ------------------------------------------------------------------ assembly and checks
    def assemble(self) -> Assembled:
        """Stack the declarations into vectors and matrices (checks sizes)."""
        n = len(self._coords)
        problems = []
        if n == 0:
            raise ParameterError(f"{self.name}: no coordinates declared",
                                 "call add_coordinates(...) first")
        M = ca.SX(n, n)
        for k, Mk in enumerate(self._mass):
            if Mk.shape != (n, n):
                problems.append(f"mass matrix contribution {k} has shape {Mk.shape}, "
                                f"expected ({n}, {n}) for {n} coordinates")
            else:
                M += Mk
        if not self._mass:
            problems.append("no mass matrix: call add_mass_matrix(M) or add_lagrangian(T, U)")
        f = ca.SX(n, 1)
        for k, (idx, fk) in enumerate(self._forces):
            if idx is not None:
                if fk.numel() != 1:
                    problems.append(f"force {k} on coordinate {self._coords[idx]!r} "
                                    f"must be a scalar, got shape {fk.shape}")
                    continue
                e = ca.SX(n, 1)
                e[idx] = fk
                f += e
            elif fk.numel() == 1 and n > 1:
                problems.append(f"force {k} is a scalar but there are {n} coordinates; pass an "
                                f"{n}-vector or coordinate=NAME")
            elif fk.numel() != n:
                problems.append(f"force {k} has {fk.numel()} entries, expected {n}")
            else:
                f += ca.reshape(fk, n, 1)
        m = len(self._constraints)
        if m > n:
            problems.append(f"{m} constraints for {n} coordinates: a mechanism needs at most "
                            f"as many constraints as coordinates")
        missing = [s for s in self._states if s not in self._s_rhs]
        if missing:
            problems.append(f"right-hand side missing for state(s) {', '.join(missing)}: call "
                            "set_state_rhs(name, rhs)")
        for s, r in self._s_rhs.items():
            if r.numel() != 1:
                problems.append(f"right-hand side of state {s!r} must be a scalar")
        if problems:
            raise ParameterError(f"{self.name}: " + "; ".join(problems),
                                 "fix the declarations listed")
        return Assembled(
            name=self.name, t=self.t, q=self.q, v=self.v, a=self.a, lam=self.lam, s=self.s,
            p=self.p, M=M, f=f, g=ca.vertcat(*[g for _, g in self._constraints]),
            s_rhs=ca.vertcat(*[self._s_rhs[s] for s in self._states]),
            s_init=ca.vertcat(*[self._s_init[s] for s in self._states]),
            outputs=ca.vertcat(*self._outputs.values()),
            coordinate_names=list(self._coords), constraint_names=self.constraint_names,
            state_names=list(self._states), parameter_names=list(self._params),
            parameter_defaults=dict(self._defaults), output_names=list(self._outputs))

    def _dependency_problems(self, A: Assembled) -> list[str]:
        """Expressions that depend on symbols they may not (or on undeclared symbols)."""
        role = {}
        for c, q, v, a in zip(self._coords, self._q, self._v, self._a, strict=True):
            role[q.name()] = f"coordinate {c!r}"
            role[v.name()] = f"velocity of {c!r}"
            role[a.name()] = f"acceleration of {c!r}"
        for c, lam in zip(self.constraint_names, self._lam, strict=True):
            role[lam.name()] = f"multiplier of constraint {c!r}"
        for s in self._states:
            role[s] = f"state {s!r}"
        for p in self._params:
            role[p] = f"parameter {p!r}"
        role["t"] = "time"
        base = [A.t, A.p]
        checks = [
            ("mass matrix", A.M, [A.q] + base, "positions, time and parameters"),
            ("forces", A.f, [A.q, A.v, A.a, A.lam, A.s] + base,
             "positions, velocities, accelerations, multipliers, states, time, parameters"),
            ("constraints", A.g, [A.q] + base, "positions, time and parameters"),
            ("state right-hand sides", A.s_rhs, [A.q, A.v, A.a, A.lam, A.s] + base,
             "positions, velocities, accelerations, multipliers, states, time, parameters"),
            ("state initial values", A.s_init, [A.p], "parameters"),
            ("outputs", A.outputs, [A.q, A.v, A.a, A.lam, A.s] + base,
             "positions, velocities, accelerations, multipliers, states, time, parameters"),
        ]
        problems = []
        for what, expr, allowed, words in checks:
            fn = ca.Function("check", allowed, [expr], {"allow_free": True})
            if fn.has_free():
                bad = [s.name() for s in fn.free_sx()]
                desc = [role.get(b, f"undeclared symbol {b!r}") for b in bad]
                problems.append(f"{what} depend on {', '.join(desc)} (allowed: {words}); "
                                "declare symbols through the Mechanism (add_parameter, "
                                "add_coordinates, ...)")
        return problems

    def validate(self, q0=None, p: Mapping[str, float] | None = None, t0: float = 0.0) -> None:
        """Check the declarations; raise one :class:`ParameterError` listing every problem.

        Checks sizes, missing right-hand sides, dependencies (e.g. a mass matrix that depends
        on velocities, or a symbol created outside the mechanism — no free symbols remain), and,
        if ``q0`` is given, at that point: finite values, a symmetric positive definite mass
        matrix and a constraint Jacobian of full row rank (names the dependent constraints).

        Parameters
        ----------
        q0
            Initial coordinates (sequence or mapping by name), optional.
        p
            Parameter values (defaults fill the rest).
        t0
            Time of the point check.
        """
        A = self.assemble()
        problems = self._dependency_problems(A)
        if problems:
            raise ParameterError(f"{self.name}: " + "; ".join(problems),
                                 "fix the declarations listed")
        if q0 is None:
            return
        pv = parameter_vector(A, p)
        qv = named_vector(q0, A.coordinate_names, "q0")
        fn = ca.Function("point", [A.t, A.q, A.p],
                         [A.M, A.g, ca.jacobian(A.g, A.q)])
        M, g, G = (np.asarray(x, dtype=float) for x in fn(t0, qv, pv))
        problems = point_problems(M, G, g, A.constraint_names)
        if problems:
            raise ParameterError(f"{self.name} at q0: " + "; ".join(problems),
                                 "check the parameter values and the initial position")

    def build(self, drift: str = "baumgarte", alpha: float | None = None):
        """Build the index-1 DAE (see :class:`~xh_dae.solvers.mechanism_dae.MechanismDAE`).

        Parameters
        ----------
        drift
            Constraint drift control: ``"baumgarte"`` (default) or ``"none"``.
        alpha
            Baumgarte rate in 1/s (default
            :data:`~xh_dae.solvers.mechanism_dae.DEFAULT_ALPHA`).

        Returns
        -------
        MechanismDAE
        """
        A = self.assemble()
        problems = self._dependency_problems(A)
        if problems:
            raise ParameterError(f"{self.name}: " + "; ".join(problems),
                                 "fix the declarations listed")
        return MechanismDAE(A, drift=drift, alpha=alpha)
