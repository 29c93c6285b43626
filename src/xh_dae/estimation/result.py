r"""The outcome of a fit: estimates, uncertainty, identifiability in words, and what it cost.

Uncertainty (linearised, from the Jacobian at the optimum and the residual variance). With the
weighted residual :math:`r` and Jacobian :math:`J = \partial r/\partial u` of
:mod:`~xh_dae.estimation.problem`, every channel's residual variance is re-estimated after the
fit,

.. math::

    s_c^2 = \frac{\sum_{i \in c} r_i^2}{n_c\,(1 - p/n)}, \qquad
    \operatorname{Cov}(u) = \bigl(\tilde J^\mathsf{T} \tilde J\bigr)^{-1}, \quad
    \tilde J_{c} = J_{c} / s_c,

with :math:`n_c` a channel's rows and :math:`n` all rows (the priors' included), so a channel
whose noise was under- or over-estimated gets its actual scatter. Physical
covariances follow by the chain rule, :math:`\operatorname{Cov}(x) = D \operatorname{Cov}(u) D`
with :math:`D = \operatorname{diag}(\partial x/\partial u)`. Standard errors are
:math:`\sqrt{\operatorname{diag}}`; 95 % intervals are :math:`\hat u \pm t_{0.975, n-p}\,
\mathrm{se}(u)` mapped back through the transformation (for log-scaled parameters this is
:math:`\hat x \exp(\pm t\,\mathrm{se}_{\log x})`, asymmetric and positive).

Under model error (``ci="sandwich"``, the default of ``xh-fit``) the residual is not white
noise: it holds the misfit of every event the model gets slightly wrong (an impact's bounce
sequence, a lift-off a fraction of a degree early), correlated over a few degrees of crank
angle. The sandwich (heteroscedasticity- and autocorrelation-consistent, Newey–West) covariance

.. math::

    \operatorname{Cov}(u) = B^{-1} M B^{-1}\,\frac{n}{n-p}, \qquad B = J^\mathsf{T} J, \qquad
    M = \sum_{|l| \le L} \Bigl(1 - \frac{|l|}{L+1}\Bigr) \sum_t s_t\, s_{t+l}^\mathsf{T},
    \qquad s_t = \sum_c J_{c,t}^\mathsf{T} r_{c,t},

treats the misfit of each stretch of ``L`` samples (:data:`HAC_LAG_DEG` of crank angle) as one
random contribution to the estimate, instead of as ``L`` independent noise samples. With white
noise it reduces to the linearised covariance (up to its own sampling noise); with model error
it widens the intervals by how strongly the residual is correlated where the parameters act.

Model error (``"+model-error"`` in ``ci95_method``). No covariance of one record sees a bias
that repeats every revolution (a wrong rod or contact model). Its size is bounded, though: a
model error δ (in noise units) moves the scaled parameters by
:math:`\Delta u = (J^\mathsf{T}J)^{-1}J^\mathsf{T}\delta`, so by Cauchy–Schwarz
:math:`|\Delta u_i| \le \mathrm{se}^0_i\,\|\delta\|` with :math:`\mathrm{se}^0` the standard
error at unit noise. The part of δ the fit cannot absorb is what raises the reduced χ² above 1,
:math:`\|\delta_\perp\|^2 \approx (n-p)(\chi^2-1)`. A fraction κ
(:data:`MODEL_ERROR_KAPPA`) of that bound is added in quadrature as a standard uncertainty;
since the reported standard errors are at least :math:`\mathrm{se}^0\sqrt{\chi^2}`, this
multiplies them by at most (:func:`model_error_factor`)

.. math::

    F = \sqrt{1 + \kappa^2 (n-p) \max(\chi^2 - 1, 0) / \chi^2},

which does not shrink with the record's length (more samples of the same model error do not
make it smaller). κ is calibrated on the study set of the mismatch study and checked on its
hold-out set (reports/estimation/mismatch/); a fit that explains the data (χ² ≤ 1) is not
widened.

Profile-likelihood intervals (``ci="profile"``, ``xh-fit --ci profile``) replace the 95 %
intervals of the physical parameters by the values where the re-fitted cost rises by the
threshold (:mod:`~xh_dae.estimation.profile`); each estimate says which method gave its interval
(``ci95_method``), keeps the linearised one (``ci95_linear``) and marks open ends
(``ci95_open``). Standard errors and correlations stay linearised.

Identifiability. The Jacobian's columns are scaled to unit length (so the diagnosis does not
depend on units) and decomposed, :math:`\tilde J_s = U \Sigma V^\mathsf{T}`; the right singular
vector of the smallest singular value is the parameter combination the data constrain least.
The fit is declared *unidentifiable* (exit code 1) when a target parameter's 95 % interval is
wider than its bounds (a contact nuisance parameter's is only reported), or the scaled Jacobian
is numerically rank deficient
(:math:`\sigma_{min}/\sigma_{max} <` :data:`RANK_TOL`); correlations with
:math:`|\rho| >` :data:`CORRELATION_LIMIT` and estimates at a bound are reported as warnings.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from scipy import stats

from ..physics.rod import second_moment
from .parameters import PHASE

CORRELATION_LIMIT = 0.95
RANK_TOL = 1e-8
#: Bartlett window of the sandwich covariance [deg of crank angle]: the length of an impact's
#: bounce sequence on the default machine (3–10°), so that one event's misfit counts once
HAC_LAG_DEG = 10.0
#: relative 95 % half-width above which a target parameter is reported as weakly identified
WEAK_HALF_WIDTH = 0.10
#: fraction of the Cauchy–Schwarz bound on the bias from the excess misfit, added as a standard
#: uncertainty (module doc, "Model error"); the smallest value on a 0.005 grid that covers the truth
#: of d in >= 90 % of the mismatch study's study set (27/30, reports/estimation/mismatch/discussion.md)
MODEL_ERROR_KAPPA = 0.08
_BOUND_TOL = 1e-6


#: derivative ρ'(z) of scipy's robust losses, z = (r / f_scale)²
LOSS_WEIGHTS = {
    "linear": lambda z: np.ones_like(z),
    "soft_l1": lambda z: 1.0 / np.sqrt(1.0 + z),
    "huber": lambda z: np.where(z <= 1.0, 1.0, 1.0 / np.sqrt(np.maximum(z, 1.0))),
    "cauchy": lambda z: 1.0 / (1.0 + z),
    "arctan": lambda z: 1.0 / (1.0 + z * z),
}


def covariance(J: np.ndarray, r: np.ndarray, blocks: list[slice], loss: str = "linear",
               f_scale: float = 1.0) -> tuple[np.ndarray, list[float]]:
    r"""``Cov(u)`` with per-block (channel) residual variances (module doc).

    With a robust loss the rows are weighted by the loss's IRLS weights
    :math:`\rho'((r_i/f)^2)` and each channel's scale is the robust
    :math:`1.4826\,\mathrm{MAD}(r_c)`, so outliers neither pull nor widen the intervals.
    """
    n, p = J.shape
    Jt = J.copy()
    s2 = []
    if loss != "linear":
        w = LOSS_WEIGHTS[loss]((r / f_scale) ** 2)
        Jt = Jt * np.sqrt(w)[:, None]
    for b in blocks:
        nb = r[b].size
        if loss == "linear":
            v = float(r[b] @ r[b]) / max(nb * (1 - p / n), 1.0)
        else:
            v = float(1.4826 * np.median(np.abs(r[b] - np.median(r[b])))) ** 2
        s2.append(v)
        Jt[b] /= math.sqrt(v) if v > 0 else 1.0
    return _inverse(Jt.T @ Jt), s2


def _inverse(A: np.ndarray) -> np.ndarray:
    """``A⁻¹``, or the pseudo-inverse when ``A`` is singular (a rank-deficient Jacobian)."""
    try:
        inv = np.linalg.inv(A)
        if not np.all(np.isfinite(inv)):
            raise np.linalg.LinAlgError
    except np.linalg.LinAlgError:
        inv = np.linalg.pinv(A)
    return inv


def sandwich_covariance(J: np.ndarray, r: np.ndarray, blocks: list[slice], lag: int) -> np.ndarray:
    """Newey–West ``Cov(u)`` (module doc) with a Bartlett window of ``lag`` samples.

    ``blocks`` are the channels' rows, each the same samples in time order. Rows outside them
    (the priors' pseudo-observations, of unit variance and independent of the noise) add their
    information :math:`J_k^T J_k` to the meat.
    """
    n, p = J.shape
    scores = sum(J[b] * r[b][:, None] for b in blocks)
    M = scores.T @ scores
    for lg in range(1, min(int(lag), scores.shape[0] - 1) + 1):
        g = scores[lg:].T @ scores[:-lg]
        M += (1.0 - lg / (lag + 1.0)) * (g + g.T)
    inside = np.zeros(n, dtype=bool)
    for b in blocks:
        inside[b] = True
    M += J[~inside].T @ J[~inside]
    Binv = _inverse(J.T @ J)
    return Binv @ M @ Binv * (n / max(n - p, 1))


def identifiability(J: np.ndarray, names: list[str], corr: np.ndarray, at_bound: list[str],
                    too_wide: list[str], weak: list[str] | None = None,
                    weak_nuisance: list[str] | None = None) -> dict:
    """Singular values, weakest combination, correlated pairs and the verdict, in words.

    ``weak`` are target parameters that are weakly identified (a 95 % half-width above
    :data:`WEAK_HALF_WIDTH` of the value, or a strongly correlated partner): reported, not a
    failure. ``weak_nuisance`` are contact nuisance parameters the data hardly constrain.
    """
    weak, weak_nuisance = list(weak or []), list(weak_nuisance or [])
    norms = np.linalg.norm(J, axis=0)
    zero = [names[i] for i in range(len(names)) if norms[i] == 0]
    Js = J / np.where(norms > 0, norms, 1.0)
    _, sv, Vt = np.linalg.svd(Js, full_matrices=False)
    ratio = float(sv[-1] / sv[0]) if sv[0] > 0 else 0.0
    v = Vt[-1]
    v = v * np.sign(v[np.argmax(np.abs(v))])
    order = np.argsort(-np.abs(v))
    terms = [f"{v[i]:+.2f} {names[i]}" for i in order if abs(v[i]) >= 0.1]
    pairs = []
    for i in range(len(names)):
        for j in range(i + 1, len(names)):
            if abs(corr[i, j]) > CORRELATION_LIMIT:
                pairs.append({"pair": [names[i], names[j]], "correlation": float(corr[i, j])})
    messages = []
    messages.append("singular values of the column-scaled Jacobian: "
                    + ", ".join(f"{s:.3g}" for s in sv)
                    + f" (smallest/largest {ratio:.2g}); the least-constrained combination of "
                    f"(scaled) parameters is {' '.join(terms)}")
    for pr in pairs:
        a, b = pr["pair"]
        messages.append(f"{a} and {b} are strongly correlated (rho = {pr['correlation']:+.3f}): the data "
                        f"constrain mainly a combination of the two")
    for n in at_bound:
        messages.append(f"{n} is at a bound: its interval is not reliable; widen --bounds {n}=LO:HI "
                        "if the bound is not physical")
    for n in too_wide:
        messages.append(f"{n} is not identifiable from these data: its 95 % interval is wider than its "
                        "bounds")
    for n in weak:
        messages.append(f"{n} is weakly identified: its 95 % interval is wide or it trades off against "
                        "another parameter; treat its estimate with care")
    for n in weak_nuisance:
        messages.append(f"{n} (contact nuisance) is hardly constrained by these data; the targets' "
                        "intervals include its uncertainty")
    for n in zero:
        messages.append(f"{n} has no effect on the residual at the optimum")
    rank_deficient = ratio < RANK_TOL or bool(zero)
    if rank_deficient:
        messages.append("the Jacobian is numerically rank deficient: some parameter combination "
                        "cannot be determined")
    ok = not too_wide and not rank_deficient
    if ok:
        messages.insert(0, "all fitted parameters are identifiable from these data")
    return {"identifiable": ok, "singular_values": [float(s) for s in sv], "singular_ratio": ratio,
            "weakest_combination": {names[i]: float(v[i]) for i in range(len(names))},
            "correlated_pairs": pairs, "at_bound": list(at_bound), "ci_wider_than_bounds": list(too_wide),
            "weakly_identified": weak, "weak_nuisance": weak_nuisance,
            "no_effect": zero, "messages": messages}


@dataclass
class Estimate:
    """One fitted quantity: value, standard error, 95 % interval (SI)."""

    name: str
    unit: str
    value: float
    stderr: float
    ci95: tuple[float, float]
    initial: float
    bounds: tuple[float, float]
    kind: str
    #: how ``ci95`` was obtained: ``"linear"`` or ``"profile"`` (:mod:`~xh_dae.estimation.profile`)
    ci95_method: str = "linear"
    #: the linearised interval (equal to ``ci95`` when the method is linear)
    ci95_linear: tuple[float, float] | None = None
    #: (lower, upper) end open: the profile reached a bound of the search box (or flattened out
    #: below the threshold), or the linearised interval extends past a bound (its end is then
    #: not a confidence limit)
    ci95_open: tuple[bool, bool] = (False, False)
    #: why a profile interval was not computed (empty if it was, or was not asked for)
    ci95_note: str = ""

    def to_dict(self) -> dict:
        return {"value": self.value, "stderr": self.stderr, "ci95": list(self.ci95), "unit": self.unit,
                "initial": self.initial, "bounds": list(self.bounds), "kind": self.kind,
                "ci95_method": self.ci95_method,
                "ci95_linear": list(self.ci95_linear if self.ci95_linear is not None else self.ci95),
                "ci95_open": list(self.ci95_open), **({"ci95_note": self.ci95_note} if self.ci95_note else {})}


@dataclass
class FitResult:
    """Everything a fit produced (module doc); :meth:`to_dict` for ``fit.json``.

    Attributes
    ----------
    estimates
        Name -> :class:`Estimate` (nuisance parameters included).
    derived
        Extra reported quantities: E·I with E, or E with E·I; the phase in degrees.
    correlation
        Correlation matrix (order of :attr:`names`).
    identifiability
        Output of :func:`identifiability`.
    converged
        The optimiser met a convergence criterion **and** the estimate can be trusted: the fit
        explains the data (reduced χ² at most ``chi2_max``, see :attr:`explains_data`), or the
        minimum is confirmed (:attr:`minimum_confirmed`), so that the misfit is model error,
        not a wrong basin.
    minimum_confirmed
        No neighbouring minimum along the rod-preload valley is lower
        (:func:`~xh_dae.estimation.valley.walk`; where d and E·I are not both fitted: two
        starts of the initialisation ended in it).
    model_adequacy
        :func:`~xh_dae.estimation.adequacy.model_adequacy`: reduced χ², residual power by
        frequency band and by crank-angle segment, and a warning when the model does not
        explain the data to the noise level (the fit may still be trusted).
    optimiser_converged
        The optimiser met a convergence criterion (scipy ``status > 0``), whatever the χ².
    explains_data
        ``chi2_statistic <= chi2_max``: the residual is about as large as the noise. A fit in a
        wrong basin (a local minimum) leaves a reduced χ² of 1.1–24 in the recovery study.
    chi2_statistic, chi2_max
        The statistic compared (the reduced χ²; with a robust loss the mean robust residual
        variance, so that down-weighted outliers do not count) and its limit.
    initial_cost, cost
        ½ Σ r² at the initial guess and at the optimum.
    residual_rms
        Channel -> RMS of measured − fitted [m/s²].
    chi2_reduced
        Σ r² / (n − p) with the a-priori noise levels; Σ and n include the priors' rows
        (:mod:`~xh_dae.estimation.parameters`, "Prior").
    evaluations
        Simulations, Jacobians, failures and their times.
    wall_s
        Wall time of the whole fit [s].
    """

    names: list[str]
    estimates: dict
    derived: dict
    correlation: np.ndarray
    covariance: np.ndarray
    identifiability: dict
    converged: bool
    message: str
    initial_cost: float
    cost: float
    residual_rms: dict
    noise_sigma: dict
    chi2_reduced: float
    n_residuals: int
    evaluations: dict
    wall_s: float
    settings: dict = field(default_factory=dict)
    initialisation: dict | None = None
    dataset: dict = field(default_factory=dict)
    optimiser_converged: bool = True
    explains_data: bool = True
    chi2_statistic: float = float("nan")
    chi2_max: float = float("inf")
    profile: dict | None = None
    minimum_confirmed: bool = False
    model_adequacy: dict | None = None
    # arrays for plots (not in to_dict)
    angles_rad: np.ndarray | None = None
    measured: dict | None = None
    fitted: dict | None = None

    @property
    def identifiable(self) -> bool:
        return bool(self.identifiability.get("identifiable"))

    @property
    def ok(self) -> bool:
        """Converged and identifiable (exit code 0)."""
        return self.converged and self.identifiable

    def value(self, name: str) -> float:
        return self.estimates[name].value

    @property
    def ci_method(self) -> str:
        """``"profile"`` if any interval is a profile interval, else the method of the intervals."""
        methods = {e.ci95_method for e in self.estimates.values()}
        if "profile" in methods:
            return "profile"
        return next((m for m in sorted(methods) if m.startswith("sandwich")), sorted(methods)[0] if methods else "linear")

    def to_dict(self) -> dict:
        names = self.names
        return {
            "converged": self.converged,
            "identifiable": self.identifiable,
            "message": self.message,
            "optimiser_converged": self.optimiser_converged,
            "explains_data": self.explains_data,
            "minimum_confirmed": self.minimum_confirmed,
            "model_adequacy": self.model_adequacy,
            "chi2_statistic": self.chi2_statistic,
            "chi2_max": self.chi2_max,
            "ci_method": self.ci_method,
            "profile": self.profile,
            "estimates": {k: e.to_dict() for k, e in self.estimates.items()},
            "derived": self.derived,
            "correlation": {"names": names, "matrix": np.asarray(self.correlation).tolist()},
            "covariance_u": np.asarray(self.covariance).tolist(),
            "identifiability": self.identifiability,
            "initial_cost": self.initial_cost,
            "cost": self.cost,
            "cost_decreased": self.cost < self.initial_cost,
            "residual_rms_m_s2": self.residual_rms,
            "noise_sigma_m_s2": self.noise_sigma,
            "chi2_reduced": self.chi2_reduced,
            "n_residuals": self.n_residuals,
            "evaluations": self.evaluations,
            "wall_time_s": self.wall_s,
            "settings": self.settings,
            "initialisation": self.initialisation,
            "dataset": self.dataset,
        }

    def __str__(self) -> str:
        lines = []
        status = "converged" if self.converged else "NOT converged"
        ident = "identifiable" if self.identifiable else "NOT identifiable"
        lines.append(f"xh-fit: {status}, {ident} ({self.message})")
        head = f"  {'parameter':<24} {'estimate':>13} {'std. error':>11} {'95 % interval':>27}  unit"
        lines.append(head)
        for k, e in self.estimates.items():
            lo = ("(" if e.ci95_open[0] else "[")
            hi = (")" if e.ci95_open[1] else "]")
            how = f"  ({e.ci95_method})" if e.ci95_method != "linear" or e.ci95_note else ""
            if e.ci95_note:
                how = f"  (linear: {e.ci95_note})"
            lines.append(f"  {k:<24} {e.value:>13.6g} {e.stderr:>11.3g} "
                         f"{lo}{e.ci95[0]:>11.6g}, {e.ci95[1]:>11.6g}{hi}  {e.unit}{how}")
        for k, d in self.derived.items():
            if "note" in d:
                lines.append(f"  {k:<24} {d['value']:>13.6g} {'':>11} {'':>27}  {d['unit']}  ({d['note']})")
                continue
            ci = d.get("ci95")
            ci_text = f"[{ci[0]:>11.6g}, {ci[1]:>11.6g}]" if ci else " " * 27
            lines.append(f"  {k:<24} {d['value']:>13.6g} {d.get('stderr', float('nan')):>11.3g} "
                         f"{ci_text}  {d['unit']}  (derived)")
        rms = ", ".join(f"{c} {v:.4g}" for c, v in self.residual_rms.items())
        if any(any(e.ci95_open) for e in self.estimates.values()):
            lines.append("  an interval end written ( or ) is open: the cost stays below the 95 % threshold up to a "
                         "bound of the search box (or up to the last profile point)")
        lines.append(f"  residual RMS: {rms} m/s^2; reduced chi^2 {self.chi2_reduced:.3f}; "
                     f"cost {self.initial_cost:.4g} -> {self.cost:.4g}")
        ev = self.evaluations
        lines.append(f"  evaluations: {ev.get('simulations', 0)} simulations, {ev.get('jacobians', 0)} "
                     f"Jacobians ({ev.get('jacobian_method', '?')}), {ev.get('failed_simulations', 0)} failed; "
                     f"wall time {self.wall_s:.2f} s")
        if len(self.names) > 1:
            lines.append("  correlation:")
            w = max(len(n) for n in self.names)
            for i, n in enumerate(self.names):
                row = " ".join(f"{self.correlation[i, j]:+.3f}" for j in range(len(self.names)))
                lines.append(f"    {n:<{w}} {row}")
        lines.append("  identifiability:")
        for m in self.identifiability.get("messages", []):
            lines.append(f"    - {m}")
        return "\n".join(lines)


def model_error_factor(chi2: float, dof: int, kappa: float = MODEL_ERROR_KAPPA) -> float:
    """Factor on the standard errors for the model error that a reduced χ² above 1 reveals (module doc)."""
    if not (kappa > 0 and chi2 > 1.0 and dof > 0):
        return 1.0
    return math.sqrt(1.0 + kappa * kappa * dof * (chi2 - 1.0) / chi2)


def derived_estimates(pvec, estimates: dict) -> dict:
    """Estimates derived from the fitted ones: E·I <-> E (through the rod's second moment of area),
    the phase in degrees wrapped to [0, 360), the tied crosshead mass (value, stderr, 95 % interval)."""
    out = {}
    inertia = second_moment(pvec.params)
    if "rod_bending_stiffness" in estimates:
        e = estimates["rod_bending_stiffness"]
        out["rod_youngs_modulus"] = {"value": e.value / inertia, "stderr": e.stderr / inertia,
                                     "ci95": [e.ci95[0] / inertia, e.ci95[1] / inertia], "unit": "Pa"}
    if "rod_youngs_modulus" in estimates:
        e = estimates["rod_youngs_modulus"]
        out["rod_bending_stiffness"] = {"value": e.value * inertia, "stderr": e.stderr * inertia,
                                        "ci95": [e.ci95[0] * inertia, e.ci95[1] * inertia], "unit": "N m^2"}
    if PHASE in estimates:
        e = estimates[PHASE]
        wrapped = math.degrees(e.value) % 360.0
        shift = wrapped - math.degrees(e.value)
        out["phase_deg"] = {"value": wrapped, "stderr": math.degrees(e.stderr),
                            "ci95": [math.degrees(e.ci95[0]) + shift, math.degrees(e.ci95[1]) + shift],
                            "unit": "deg"}
    if pvec.tie_crosshead and "reciprocating_mass" in estimates:
        out["crosshead_mass"] = {"value": estimates["reciprocating_mass"].value,
                                 "unit": "kg", "note": "tied to reciprocating_mass"}
    return out


def t_quantile(dof: int) -> float:
    """Two-sided 95 % Student-t quantile for ``dof`` degrees of freedom."""
    return float(stats.t.ppf(0.975, max(int(dof), 1)))
