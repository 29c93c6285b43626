r"""Flexible slider crank of Simeon (Test Set for IVP Solvers), built with the mechanism builder.

Sources
    B. Simeon, "Modelling a flexible slider crank mechanism by a mixed system of DAEs and
    PDEs", Math. Modelling of Systems 2 (1996) 1–18; Test Set for IVP Solvers (F. Mazzia,
    C. Magherini, Univ. of Bari), problem "slider crank", file ``crank.f`` revision
    ``crank.F,v 1.2 2006/10/02``: subroutine ``RESMBS`` (mass matrix, forces, constraints, FE
    matrices), ``INIT`` (consistent initial values) and ``SOLN`` (reference solution at
    t = 0.1 s). The numbers below are those of the Fortran source (see
    ``../shared/benchmarks/README.md``; a widely copied port lists several initial values ten
    times too small).

Model
    Crank angle :math:`\varphi_1` (driven, :math:`\varphi_1 = \Omega t`), rod angle
    :math:`\varphi_2`, slider position :math:`x_3`, and four elastic coordinates of the rod
    :math:`q_1, q_2` (lateral modes :math:`\sin\pi\xi`, :math:`\sin 2\pi\xi`) and
    :math:`q_3, q_4` (quadratic longitudinal ansatz, :math:`q_4` the elongation at the slider
    end). With :math:`\varphi_{12} = \varphi_1 - \varphi_2`, the mass matrix is

    .. math::

        M = \begin{bmatrix}
          J_1 + m_2 L_1^2 & M_{12} & 0 & \rho L_1(-\sin\varphi_{12}\,c_1 + \cos\varphi_{12}\,c_2)^\mathsf{T}\\
          M_{12} & J_2 + q^\mathsf{T} M_q q + 2\rho\,c_{12}^\mathsf{T} q & 0 &
              \rho\,(c_{21} + B_q^\mathsf{T} q)^\mathsf{T} \\
          0 & 0 & m_3 & 0 \\
          \cdot & \cdot & 0 & M_q
        \end{bmatrix},\quad
        M_{12} = \tfrac12 L_1 L_2 m_2 \cos\varphi_{12}
                 + \rho L_1 (\sin\varphi_{12}\,c_2^\mathsf{T} q + \cos\varphi_{12}\,c_1^\mathsf{T} q),

    the forces (no gravity, no damping, linear stiffness)

    .. math::

        f_1 &= -\tfrac12 L_1 L_2 m_2 \dot\varphi_2^2 \sin\varphi_{12}
               + \rho L_1 \dot\varphi_2^2 (-\sin\varphi_{12}\,c_1^\mathsf{T}q + \cos\varphi_{12}\,c_2^\mathsf{T}q)
               - 2\rho L_1 \dot\varphi_2 (\cos\varphi_{12}\,c_1^\mathsf{T}\dot q + \sin\varphi_{12}\,c_2^\mathsf{T}\dot q),\\
        f_2 &= \tfrac12 L_1 L_2 m_2 \dot\varphi_1^2 \sin\varphi_{12}
               + \rho L_1 \dot\varphi_1^2 (\sin\varphi_{12}\,c_1^\mathsf{T}q - \cos\varphi_{12}\,c_2^\mathsf{T}q)
               - 2\rho\dot\varphi_2\,c_{12}^\mathsf{T}\dot q - 2\dot\varphi_2\,\dot q^\mathsf{T} M_q q
               - \rho\,\dot q^\mathsf{T} B_q \dot q,\\
        f_3 &= 0,\\
        f_q &= \dot\varphi_2^2 M_q q + \rho\,(\dot\varphi_2^2 c_{12}
               + L_1\dot\varphi_1^2 (\cos\varphi_{12}\,c_1 + \sin\varphi_{12}\,c_2)
               + 2\dot\varphi_2 B_q \dot q) - K_q q,

    and the constraints

    .. math::

        g_1 = L_1\sin\varphi_1 + (L_2 + q_4)\sin\varphi_2, \quad
        g_2 = x_3 - L_1\cos\varphi_1 - (L_2 + q_4)\cos\varphi_2, \quad
        g_3 = \varphi_1 - \Omega t .

    :math:`M_q, K_q, B_q, c_1, c_2, c_{12}, c_{21}` are the FE matrices of ``RESMBS``
    (:func:`fe_matrices`); :math:`\pi` is written 3.1415927 as in the source.

The test set's 24 unknowns are (positions, velocities, accelerations, multipliers) — the order of
the builder's ``x = (q, v)`` and ``z = (a, lambda)``, with the same sign convention
:math:`M a + G^\mathsf{T}\lambda = f`.
"""

from __future__ import annotations

import time

import casadi as ca
import numpy as np

from ..errors import ParameterError
from ..solvers import Mechanism

#: pi as written in the Fortran source (the difference to numpy.pi is 4.6e-8 relative).
PI_SOURCE = 3.1415927

#: Parameters of RESMBS (SI units).
PARAMETERS = {
    "m2 [kg]": 0.151104, "m3 [kg]": 0.075552, "L1 [m]": 0.15, "L2 [m]": 0.30,
    "J1 [kg m2]": 0.002727, "J2 [kg m2]": 0.0045339259, "E [Pa]": 2.0e11, "b [m]": 0.008,
    "h [m]": 0.008, "rho [kg/m3]": 7870.0, "Omega [rad/s]": 150.0,
}
#: m1 = 0.36 kg and nu = 0.30 appear in the source but do not enter the equations without gravity.

COORDINATES = ["phi1 [rad]", "phi2 [rad]", "x3 [m]", "q1 [m]", "q2 [m]", "q3 [m]", "q4 [m]"]
CONSTRAINTS = ["loop_y", "loop_x", "crank_drive"]
_SHORT = ["phi1", "phi2", "x3", "q1", "q2", "q3", "q4"]
#: Readable names of the 24 test-set components y1..y24.
LABELS = (_SHORT + [f"d{c}/dt" for c in _SHORT] + [f"d2{c}/dt2" for c in _SHORT]
          + [f"lambda_{c}" for c in CONSTRAINTS])

#: Initial values of the test set's ``crank.f`` ``init()`` (rev. 1.2, 2006), y1..y24: the
#: 9-digit positions with velocities, accelerations and multipliers consistent with them in the
#: index-2 form (velocity constraints satisfied to 1e-15). The positions leave a position-
#: constraint residual of 2.03e-10 m (x3 = 0.450016933 has 9 digits), which the index-2 form
#: keeps. Copies: the R deTestSet / C Radau5 / Python ports of crank.f (see the module doc of
#: tests/test_simeon.py).
INITIAL = np.array([
    0.0, 0.0, 0.450016933, 0.0, 0.0, 0.103339863e-4, 0.169327969e-4,
    150.0, -7.499576703969453e1, -2.689386719979040e-6, 4.448961125815990e-1,
    4.634339319238670e-3, -1.785910760000550e-6, -2.689386719979040e-6,
    0.0, -1.344541576709835e-3, -5.062194924490193e3, -6.829725665986310e-5,
    1.813207639590617e-20, -4.268463266810281, 2.098339029337557e-1,
    -6.552727150584648e-8, 3.824589509350831e2, -4.635908708561371e-9,
])

#: Reference solution at t = 0.1 s of the test set's ``crank.f`` (``solut``; deTestSet
#: ``cranksoln``): "MEBDFI applied to slider crank problem, tend = 0.1, ATOL = RTOL = 1d-14,
#: h = 1d-12", index-2 formulation, y1..y24.
REFERENCE = np.array([
    0.1500000000000104e2, -0.3311734988256260, 0.1697373328427860, 0.1893192899613509e-3,
    0.2375751249879174e-4, -0.5323896770569702e-5, -0.8363313279112129e-5,
    0.1500000000000000e3, 0.6025346755138369e2, -0.8753116326670527e1, -0.3005541400289738e-1,
    -0.5500431812571696e-2, 0.4974111734266989e-3, 0.1105560003626645e-2,
    0.0, 0.6488737541276957e4, 0.2167938629509884e4, 0.3391137060286523e2,
    0.1715134772216488, -0.1422449408912512e1, 0.1003946428124810e1,
    -0.6232935833287916e2, -0.1637920993367306e3, 0.2529857947066878e2,
])

#: Older initial values, ``INIT`` of the MEBDFI driver ``cranki.f`` (J. Cash, 2000; those of
#: ../shared/benchmarks/README.md): the same positions, velocities given to 9 digits (they
#: violate the velocity constraints by 1.2e-8).
INITIAL_CRANKI = np.array([
    0.0, 0.0, 0.450016933, 0.0, 0.0, 0.103339863e-4, 0.169327969e-4,
    150.0, -74.9957670, -0.268938672e-5, 0.444896105, 0.463434311e-2, -0.178591076e-5,
    -0.268938672e-5,
    0.0, -1.344541576008661e-3, -5.062194923138079e3, -6.833142732779555e-5,
    1.449382650173157e-8, -4.268463211410861, 2.098334687947376e-1,
    -6.397251492537153e-8, 3.824589508329281e2, -4.376060460948886e-9,
])

#: Older reference at t = 0.1 s, ``SOLN`` of ``cranki.f`` (no method stated). It satisfies the
#: position constraints to 6e-17 although its initial positions violate them by 2e-10, so it is
#: not the index-2 solution from those initial values; it agrees with :data:`REFERENCE` to
#: scd 5.4 (positions), 3.1 (velocities), 1.9 (accelerations), 5.2 (multipliers).
REFERENCE_CRANKI = np.array([
    1.5e1, -3.311734987910881e-1, 1.697373326718410e-1, 1.893192460247178e-4,
    2.375751865617931e-5, -5.323907988763734e-6, -8.363283141616840e-6,
    1.5e2, 6.025346682645789e1, -8.753116989887888, -3.005536801092212e-2,
    -5.500488291932075e-3, 4.978243404809343e-4, 1.104933470696396e-3,
    0.0, 6.488722210234531e3, 2.167924253080623e3, 3.391435115267547e1,
    1.699107480197843e-1, -1.415799354959001, 9.903251655235532e-1,
    -6.232893262533717e1, -1.637910131687472e2, 2.529853213732781e1,
])
REFERENCES = {"testset": REFERENCE, "cranki": REFERENCE_CRANKI}
#: How the initial values are used: ``index2`` as the test set's default formulation (positions
#: and velocities as given, no Baumgarte term: the solution keeps g(q, t) = g(q0, 0), the
#: index-2 form's invariant), ``projected`` onto g = 0 and dg/dt = 0 first (the builder's
#: default, with its Baumgarte stabilisation).
FORMULATIONS = ("index2", "projected")
T_END = 0.1
GROUPS = {"positions": slice(0, 7), "velocities": slice(7, 14),
          "accelerations": slice(14, 21), "multipliers": slice(21, 24)}


def fe_matrices(rho, E, b, h, L2, pi=PI_SOURCE):
    """FE matrices of the rod as in RESMBS: ``MQ, KQ, BQ`` (4 x 4) and ``c1, c2, c12, c21``.

    Works with floats or CasADi expressions. ``MQ`` includes the density; the vectors and
    ``BQ`` are volumes (multiplied by ``rho`` where they are used).
    """
    facm, fack, facb = rho * b * h * L2, E * b * h / L2, b * h * L2
    Z = ca.SX if any(isinstance(x, ca.SX) for x in (rho, E, b, h, L2)) else None
    zeros = (lambda r, c: ca.SX.zeros(r, c)) if Z is not None else (lambda r, c: np.zeros((r, c)))
    MQ, KQ, BQ = zeros(4, 4), zeros(4, 4), zeros(4, 4)
    MQ[0, 0] = facm * 0.5
    MQ[1, 1] = facm * 0.5
    MQ[2, 2] = facm * 8.0
    MQ[2, 3] = MQ[3, 2] = facm * 1.0
    MQ[3, 3] = facm * 2.0
    KQ[0, 0] = fack * pi**4 / 24.0 * (h / L2) ** 2
    KQ[1, 1] = fack * pi**4 * 2.0 / 3.0 * (h / L2) ** 2
    KQ[2, 2] = fack * 16.0 / 3.0
    KQ[2, 3] = KQ[3, 2] = -fack * 8.0 / 3.0
    KQ[3, 3] = fack * 7.0 / 3.0
    BQ[0, 2] = -facb * 16.0 / pi**3
    BQ[0, 3] = facb * (8.0 / pi**3 - 1.0 / pi)
    BQ[1, 3] = facb * 0.5 / pi
    BQ[2, 0] = facb * 16.0 / pi**3
    BQ[3, 0] = -facb * (8.0 / pi**3 - 1.0 / pi)
    BQ[3, 1] = -facb * 0.5 / pi
    c1, c2, c12, c21 = zeros(4, 1), zeros(4, 1), zeros(4, 1), zeros(4, 1)
    c1[2], c1[3] = facb * 2.0 / 3.0, facb / 6.0
    c2[0] = facb * 2.0 / pi
    c12[2], c12[3] = L2 * facb / 3.0, L2 * facb / 6.0
    c21[0], c21[1] = L2 * facb / pi, -L2 * facb * 0.5 / pi
    return MQ, KQ, BQ, c1, c2, c12, c21


def simeon_mechanism(pi: float = PI_SOURCE) -> Mechanism:
    """The flexible slider crank as a :class:`~xh_dae.solvers.Mechanism` (see module docstring).

    All physical constants are named parameters (:data:`PARAMETERS` are the defaults).
    """
    mech = Mechanism("simeon_slider_crank")
    P = {k: mech.add_parameter(k, v, k.split("[")[-1].rstrip("]")) for k, v in
         PARAMETERS.items()}
    m2, m3, L1, L2 = P["m2 [kg]"], P["m3 [kg]"], P["L1 [m]"], P["L2 [m]"]
    J1, J2, rho, Om = P["J1 [kg m2]"], P["J2 [kg m2]"], P["rho [kg/m3]"], P["Omega [rad/s]"]
    MQ, KQ, BQ, c1, c2, c12, c21 = fe_matrices(rho, P["E [Pa]"], P["b [m]"], P["h [m]"], L2, pi)
    Q, V, _ = mech.add_coordinates(*COORDINATES)
    p1, p2, x3 = Q[0], Q[1], Q[2]
    w1, w2 = V[0], V[1]
    q, qd = Q[3:], V[3:]
    s12, c12a = ca.sin(p1 - p2), ca.cos(p1 - p2)
    dot = ca.dot
    M = ca.SX.zeros(7, 7)
    M[0, 0] = J1 + m2 * L1**2
    M[0, 1] = M[1, 0] = (0.5 * L1 * L2 * m2 * c12a
                         + rho * L1 * (s12 * dot(c2, q) + c12a * dot(c1, q)))
    M[1, 1] = J2 + ca.bilin(MQ, q, q) + 2.0 * rho * dot(c12, q)
    M[2, 2] = m3
    row1 = rho * L1 * (-s12 * c1 + c12a * c2)
    row2 = rho * c21 + rho * ca.mtimes(BQ.T, q)
    for i in range(4):
        M[0, 3 + i] = M[3 + i, 0] = row1[i]
        M[1, 3 + i] = M[3 + i, 1] = row2[i]
    M[3:, 3:] = MQ
    mech.add_mass_matrix(M)
    f = ca.SX.zeros(7, 1)
    f[0] = (-0.5 * L1 * L2 * m2 * w2**2 * s12
            + rho * L1 * w2**2 * (-s12 * dot(c1, q) + c12a * dot(c2, q))
            - 2.0 * rho * L1 * w2 * (c12a * dot(c1, qd) + s12 * dot(c2, qd)))
    f[1] = (0.5 * L1 * L2 * m2 * w1**2 * s12
            + rho * L1 * w1**2 * (s12 * dot(c1, q) - c12a * dot(c2, q))
            - 2.0 * rho * w2 * dot(c12, qd) - 2.0 * w2 * ca.bilin(MQ, qd, q)
            - rho * ca.bilin(BQ, qd, qd))
    f[3:] = (w2**2 * ca.mtimes(MQ, q)
             + rho * (w2**2 * c12 + L1 * w1**2 * (c12a * c1 + s12 * c2)
                      + 2.0 * w2 * ca.mtimes(BQ, qd))
             - ca.mtimes(KQ, q))
    mech.add_force(f)
    q4 = q[3]
    mech.add_constraint("loop_y", L1 * ca.sin(p1) + (L2 + q4) * ca.sin(p2))
    mech.add_constraint("loop_x", x3 - L1 * ca.cos(p1) - (L2 + q4) * ca.cos(p2))
    mech.add_constraint("crank_drive", p1 - Om * mech.t)
    return mech


def scd(y: np.ndarray, ref: np.ndarray = REFERENCE, mixed: bool = True) -> float:
    r"""Significant correct digits, :math:`-\log_{10}\max_i e_i`.

    :math:`e_i = |y_i - y_i^{ref}| / |y_i^{ref}|` where the reference is non-zero; with
    ``mixed`` the absolute error :math:`|y_i - y_i^{ref}|` where it is zero (the test set's
    "mixed" variant), else those components are skipped. Infinite if the errors are all zero.
    """
    y, ref = np.asarray(y, float), np.asarray(ref, float)
    nz = ref != 0
    err = np.abs(y - ref)
    err = np.where(nz, err / np.where(nz, np.abs(ref), 1.0), err)
    if not mixed:
        err = err[nz]
    e = float(np.max(err)) if err.size else 0.0
    return float("inf") if e == 0 else float(-np.log10(e))


def component_scales(dae, q0, v0, *, project: bool, alpha: float | None,
                     compiled: bool | str = "auto") -> np.ndarray:
    r"""Typical magnitude of each of the 24 components on [0, 0.1] s, for the absolute tolerances.

    :math:`s_i = \max_t |y_i(t)|` from a coarse solve (rtol 1e-8) of the same formulation,
    floored at 1e-6 of the largest magnitude of its group (the crank acceleration is identically
    zero). No reference value enters.
    """
    grid = np.linspace(0.0, T_END, 201)
    sol = dae.solve(grid, q0, v0, rtol=1e-8, atol=1e-12, compiled=compiled, alpha=alpha, project=project)
    s = np.concatenate([np.max(np.abs(a), axis=0) for a in (sol.q, sol.v, sol.a, sol.lam)])
    for sl in GROUPS.values():
        s[sl] = np.maximum(s[sl], 1e-6 * np.max(s[sl]))
    return s


def run(rtol: float = 1e-14, atol: float | str | None = "scaled", alpha: float | None = None,
        compiled: bool | str = "auto", dae=None, pi: float = PI_SOURCE, formulation: str = "index2",
        reference: str = "testset", initial: str = "testset", **options) -> dict:
    """Solve the benchmark on [0, 0.1] s and score it against a published reference.

    Parameters
    ----------
    rtol
        IDAS relative tolerance (default 1e-14, as the reference's MEBDFI run; measured scd against
        it: rtol 1e-10 -> positions 7.4, velocities 5.0; 1e-12 -> 9.0, 6.5; 1e-14 -> 9.9, 7.5).
    atol
        ``"scaled"`` (default): ``rtol`` times each component's magnitude
        (:func:`component_scales`; the elastic coordinates are ~1e-5 m, the rigid ones ~1, the
        accelerations ~1e3); a number for one absolute tolerance; ``None`` for ``rtol * 1e-4``.
    alpha
        Baumgarte rate (1/s); default 0 for ``index2``, the builder's for ``projected``.
    compiled
        Compiled or interpreted DAE code (see :meth:`MechanismDAE.oracle`).
    dae
        A built ``simeon_mechanism().build()`` to reuse (saves the build time).
    pi
        Value of pi in the FE matrices when ``dae`` is not given (default: the source's).
    formulation
        One of :data:`FORMULATIONS`.
    reference, initial
        ``"testset"`` (crank.f: :data:`REFERENCE`, :data:`INITIAL`) or ``"cranki"``
        (:data:`REFERENCE_CRANKI`, :data:`INITIAL_CRANKI`).
    **options
        Further IDAS options (e.g. ``max_multistep_order``).

    Returns
    -------
    dict
        ``t``, ``y`` (24 values in the test set's order), ``scd`` (all components, mixed),
        ``scd_<group>`` for positions, velocities, accelerations, multipliers against
        ``reference``, ``scd_other_reference`` (the same against the other one), ``scd_mode``,
        ``wall_s`` (solve), ``build_s``, ``steps``, ``compiled``, ``rtol``, ``atol``, ``alpha``,
        ``formulation``, ``reference``, ``initial``, ``drift`` (max |g| on [0, 0.1] s) and
        ``g_end`` (max |g| at 0.1 s).
    """
    if formulation not in FORMULATIONS:
        raise ParameterError(f"unknown formulation {formulation!r}", f"use one of {', '.join(FORMULATIONS)}")
    for what, key in (("reference", reference), ("initial values", initial)):
        if key not in REFERENCES:
            raise ParameterError(f"unknown {what} {key!r}", f"use one of {', '.join(REFERENCES)}")
    t_build = time.perf_counter()
    if dae is None:
        dae = simeon_mechanism(pi).build()
    build_s = time.perf_counter() - t_build
    y0 = INITIAL if initial == "testset" else INITIAL_CRANKI
    q0, v0 = y0[:7], y0[7:14]
    project = formulation == "projected"
    if alpha is None and not project:
        alpha = 0.0
    dae.oracle(compiled)  # compile (or load) outside the timed solve
    if isinstance(atol, str):
        if atol != "scaled":
            raise ParameterError(f"unknown atol {atol!r}", "use 'scaled' or a positive number")
        atol_used = rtol * component_scales(dae, q0, v0, project=project, alpha=alpha, compiled=compiled)
    else:
        atol_used = rtol * 1e-4 if atol is None else float(atol) if np.ndim(atol) == 0 else \
            np.asarray(atol, dtype=float)
    grid = np.linspace(0.0, T_END, 101)
    t0 = time.perf_counter()
    sol = dae.solve(grid, q0, v0, rtol=rtol, atol=atol_used, compiled=compiled, alpha=alpha,
                    project=project, **options)
    wall = time.perf_counter() - t0
    y = np.concatenate([sol.q[-1], sol.v[-1], sol.a[-1], sol.lam[-1]])
    ref = REFERENCES[reference]
    other = next(k for k in REFERENCES if k != reference)
    out = {"t": float(sol.t[-1]), "y": y.tolist(), "scd": scd(y, ref)}
    for name, sl in GROUPS.items():
        out[f"scd_{name}"] = scd(y[sl], ref[sl])
    out["scd_other_reference"] = {"reference": other, "scd": scd(y, REFERENCES[other]),
                                  **{name: scd(y[sl], REFERENCES[other][sl]) for name, sl in GROUPS.items()}}
    out.update({
        "scd_mode": "relative error where the reference is non-zero, absolute where it is 0 "
                    "(test set 'mixed'; only y15 has a zero reference)",
        "wall_s": wall, "build_s": build_s, "steps": int(sol.stats.get("nsteps", -1)),
        "compiled": bool(sol.stats.get("compiled")), "rtol": rtol,
        "atol": "scaled" if isinstance(atol, str) else "vector" if np.ndim(atol_used) else atol_used,
        "atol_min": float(np.min(atol_used)), "atol_max": float(np.max(atol_used)),
        "alpha": sol.stats.get("baumgarte_alpha"), "formulation": formulation,
        "reference": reference, "initial": initial, "drift": sol.drift,
        "g_end": float(np.max(np.abs(sol.g[-1]))),
    })
    return out
