"""The assembled mechanism and the checks on its numbers, shared by the builder and the DAE.

:class:`Assembled` is what :meth:`~xh_dae.solvers.mechanism.Mechanism.assemble` produces and
:class:`~xh_dae.solvers.mechanism_dae.MechanismDAE` consumes: the mechanism's symbols and
stacked expressions. The helpers turn user values into vectors in declaration order
(:func:`named_vector`, :func:`parameter_vector`) and diagnose a mechanism at one point
(:func:`point_problems`). They live here, below both, so that the builder imports the DAE and
not the other way round as well.
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass

import casadi as ca
import numpy as np

from ..errors import ParameterError


@dataclass
class Assembled:
    """The mechanism's symbols and expressions, sized and stacked (input of MechanismDAE)."""

    name: str
    t: ca.SX
    q: ca.SX
    v: ca.SX
    a: ca.SX
    lam: ca.SX
    s: ca.SX
    p: ca.SX
    M: ca.SX
    f: ca.SX
    g: ca.SX
    s_rhs: ca.SX
    s_init: ca.SX
    outputs: ca.SX
    coordinate_names: list[str]
    constraint_names: list[str]
    state_names: list[str]
    parameter_names: list[str]
    parameter_defaults: dict[str, float | None]
    output_names: list[str]


def named_vector(values, names: Sequence[str], what: str) -> np.ndarray:
    """A float vector ordered like ``names`` from a sequence or a mapping by name."""
    if isinstance(values, Mapping):
        unknown = [k for k in values if k not in names]
        missing = [k for k in names if k not in values]
        if unknown or missing:
            raise ParameterError(
                f"{what}: " + "; ".join(
                    ([f"unknown names {', '.join(map(repr, unknown))}"] if unknown else [])
                    + ([f"missing {', '.join(map(repr, missing))}"] if missing else [])),
                f"valid names: {', '.join(names)}")
        out = np.array([float(values[k]) for k in names])
    else:
        out = np.asarray(values, dtype=float).ravel()
        if out.size != len(names):
            raise ParameterError(f"{what} has {out.size} values, expected {len(names)} "
                                 f"({', '.join(names)})", "pass one value per name")
    if not np.all(np.isfinite(out)):
        bad = [n for n, x in zip(names, out, strict=True) if not np.isfinite(x)]
        raise ParameterError(f"{what}: non-finite values for {', '.join(bad)}",
                             "pass finite numbers")
    return out


def parameter_vector(A: Assembled, values: Mapping[str, float] | Iterable[float] | None
                     ) -> np.ndarray:
    """Parameter values in declaration order: ``values`` (mapping by name) over defaults."""
    names = A.parameter_names
    if values is not None and not isinstance(values, Mapping):
        return named_vector(values, names, "parameters")
    values = dict(values or {})
    unknown = [k for k in values if k not in names]
    if unknown:
        raise ParameterError(f"unknown parameter(s) {', '.join(map(repr, unknown))}",
                             f"valid parameters: {', '.join(names) or 'none'}")
    merged = {}
    for n in names:
        val = values.get(n, A.parameter_defaults.get(n))
        if val is None:
            raise ParameterError(f"no value for parameter {n!r} (it has no default)",
                                 "pass it in the parameter values")
        merged[n] = val
    return named_vector(merged, names, "parameters")


def point_problems(M: np.ndarray, G: np.ndarray, g: np.ndarray,
                   constraint_names: Sequence[str]) -> list[str]:
    """Numerical problems of a mechanism at one point: NaN, M not SPD, rank-deficient G."""
    problems = []
    if not np.all(np.isfinite(M)):
        problems.append("the mass matrix has NaN/Inf entries")
        return problems
    if not (np.all(np.isfinite(G)) and np.all(np.isfinite(g))):
        problems.append("the constraints or their Jacobian have NaN/Inf entries")
        return problems
    scale = max(np.max(np.abs(M)), 1e-300)
    if np.max(np.abs(M - M.T)) > 1e-10 * scale:
        problems.append("the mass matrix is not symmetric")
    # The index-1 system [M Gᵀ; G 0] is regular iff G has full row rank and M is positive
    # definite on the motions the constraints allow (the null space of G); M itself may be
    # singular (a massless conrod, a driven crank).
    Ms = 0.5 * (M + M.T)
    if G.shape[0]:
        _, sv_g, vt = np.linalg.svd(G)
        r_g = int(np.sum(sv_g > max(sv_g[0], 1e-300) * 1e-10))
        null = vt[r_g:].T
        Ms = null.T @ Ms @ null if null.size else np.zeros((0, 0))
    eig = np.linalg.eigvalsh(Ms) if Ms.size else np.array([np.inf])
    if eig[0] <= 1e-14 * scale:
        problems.append(f"the mass matrix is not positive definite on the motions the constraints "
                        f"allow (smallest eigenvalue {eig[0]:.3g}); every free motion needs inertia")
    m = G.shape[0]
    if m:
        u, sv, _ = np.linalg.svd(G)
        tol = max(sv[0], 1e-300) * 1e-10
        rank = int(np.sum(sv > tol))
        if rank < m:
            null = u[:, rank:]
            weight = np.sum(null**2, axis=1)
            involved = [c for c, w in zip(constraint_names, weight, strict=True) if w > 1e-6]
            problems.append(f"the constraint Jacobian has rank {rank} < {m}: constraints "
                            f"{', '.join(map(repr, involved))} are redundant or the position is "
                            "singular (e.g. a dead centre); remove a redundant constraint or "
                            "start away from the singular position")
    return problems
