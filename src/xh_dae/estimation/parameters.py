r"""What a fit estimates: model parameters, derived parameters and nuisance parameters.

Each fitted quantity is a :class:`FitParameter` with bounds and a transformation to the
optimiser's coordinate :math:`u`. A bounded parameter is mapped onto the unit interval,

.. math::

    u = \frac{T(x) - T(x_{lo})}{T(x_{hi}) - T(x_{lo})}, \qquad
    T = \log \text{ if } x_{lo} > 0 \text{ (positive parameters)}, \quad T = \text{id otherwise},

so that every coordinate is O(1), a step in ``u`` is a relative step for positive parameters,
and the bounds are :math:`0 \le u \le 1`. Unbounded nuisance parameters use
:math:`u = (x - x_0)/s` with a scale ``s``.

Kinds
-----
``model``
    A numeric parameter of the parameter set (``subsidence``, ``reciprocating_mass``, ...).
    ``crosshead_mass`` stays tied to ``reciprocating_mass`` (the parameter set's rule) unless it
    was given a value of its own or is fitted itself.
``derived``
    :data:`DERIVED`: the rod's bending stiffness ``rod_bending_stiffness`` :math:`EI` [N m²] is
    fitted directly (it is what the data sees: the rod enters the DAE only through
    :math:`EI/L^3`, and the rod mass through ρA) and applied to the model as
    :math:`E = EI / I`, :math:`I = \pi D^4/64` with the rod diameter held. Its bounds come from
    ``--bounds rod_bending_stiffness=LO:HI`` or, if not given, from the parameter set's bounds
    of ``rod_youngs_modulus`` times :math:`I`.
``nuisance``
    ``phase`` [rad]: crank angle at the first sample when the file has no crank-angle column,
    :math:`\theta_i = \omega (t_i - t_0) + \varphi`; ``bias:<channel>`` [m/s²]: a constant sensor
    offset added to the model channel; ``gain:<channel>`` [-]: the sensor's gain, multiplying the
    model channel (an accelerometer's sensitivity is known to a few per cent only).

Prior
-----
A parameter may carry a Gaussian prior centred on its initial value, ``prior_sigma`` [its SI
unit]: the residual gains the row :math:`(x - x_0)/\sigma_p` (:mod:`~xh_dae.estimation.problem`).
The sensor gains carry one by default, :data:`GAIN_SIGMA`: API 670 asks of a machinery-protection
accelerometer a sensitivity within ±5 % of nominal at its test temperature (20–30 °C), taken
here as one standard deviation; over its operating range (−55 to 120 °C) it allows ±20 %, so a
sensor far from room temperature and not recalibrated there wants a wider prior. Without it the
gain of ``a_y3`` trades against d and m3 scaled together, and on short records χ² hardly
changes along that valley (reports/estimation/discussion.md).
A prior σ of ``None`` leaves the gains free. With a robust loss (``OptimiserOptions.loss``) the
prior rows are robustified like the channels' rows, in the fit and in the covariance's IRLS
weights alike: beyond ``f_scale`` prior standard deviations (15 % of gain at the defaults) the
penalty grows like the loss's tails, not quadratically.

Roles
-----
A model parameter is a *target* (what the user asked for: d, m3, E·I by default) or a *contact*
nuisance (:data:`CONTACT_NUISANCE`): the guide contact's restitution, clearance and stiffness
are never known for a real machine, and the fit's estimates of the targets are biased by
10–40 % when they are held at wrong values (issue 9; a contact stiffness ×0.5 or ×1.5 alone
moved d by 17–30 %), so they are fitted beside the targets. Their bounds
come from the parameter set's [bounds] or, if absent, :func:`contact_bounds`. Contact nuisance
parameters are reported but do not decide whether the fit is identifiable.

The crosshead's vertical mass ``crosshead_mass`` is an *inertia* nuisance
(:data:`INERTIA_NUISANCE`): the parameter set ties it to the reciprocating mass (the paper's
model), but on a machine the piston and most of the rod ride in the cylinder and do not move
with the crosshead vertically, and a tie held at 0.6–0.9 × m3 biased d by up to 42 % in the
mismatch study (reports/estimation/mismatch/discussion.md). It is fitted beside the targets,
from the tied value, and reported like the contact nuisances.
"""

from __future__ import annotations

import difflib
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import numpy as np

from ..errors import ParameterError, UsageError
from ..parameters import SPECS
from ..physics.rod import second_moment

#: the default parameters of ``xh-fit``
DEFAULT_FIT = ("subsidence", "reciprocating_mass", "rod_bending_stiffness")
#: contact parameters fitted as nuisance by default (module doc, "Roles")
CONTACT_NUISANCE = ("restitution", "guide_clearance", "contact_stiffness")
#: the crosshead's vertical inertia, fitted apart from the reciprocating mass by default (module doc, "Roles")
INERTIA_NUISANCE = ("crosshead_mass",)
#: every model parameter fitted as nuisance by default
MODEL_NUISANCE = CONTACT_NUISANCE + INERTIA_NUISANCE
PHASE = "phase"
BIAS_PREFIX = "bias:"
GAIN_PREFIX = "gain:"
#: standard deviation of the sensor gains' prior (module doc, "Prior"): API 670's ±5 % sensitivity tolerance
GAIN_SIGMA = 0.05
#: the accepted range of the gains' prior standard deviation: below 1e-4 (0.01 %, finer than any
#: calibration) the prior row (g - 1)/σ overflows the fit's steps; above 1 the prior says nothing
#: (a σ of ``None`` says that)
GAIN_SIGMA_RANGE = (1e-4, 1.0)


def check_gain_sigma(sigma: float) -> float:
    """``sigma`` as a float if it lies in :data:`GAIN_SIGMA_RANGE` (which rejects nan and inf);
    otherwise a :class:`~xh_dae.errors.UsageError` naming the range."""
    lo, hi = GAIN_SIGMA_RANGE
    try:
        s = float(sigma)
    except (TypeError, ValueError):
        s = math.nan
    if not lo <= s <= hi:
        raise UsageError(f"the gains' prior standard deviation {sigma!r} is not in [{lo:g}, {hi:g}]",
                         "give a standard deviation in that range (for example 0.02 for a sensor "
                         "calibrated on site), or no prior")
    return s


def contact_bounds(name: str, params) -> tuple[float, float]:
    """Default search bounds of a contact nuisance parameter without bounds in the parameter set.

    Restitution: 0.1–0.99, the range of oil-lubricated to nearly elastic impacts; clearance: half
    to twice the nominal value (wear opens a guide clearance, and a drawing's value is nominal);
    contact stiffness: a tenth to ten times the nominal value (the shoe's lining, its oil film
    and the guide's support are known to an order of magnitude at best); crosshead mass: a tenth
    to twice the set's value (the vertical share of the reciprocating mass is rarely known).
    """
    if name == "restitution":
        return 0.1, 0.99
    if name == "contact_stiffness":
        k = float(params["contact_stiffness"])
        return 0.1 * k, 10.0 * k
    if name == "guide_clearance":
        c = float(params["guide_clearance"])
        return 0.5 * c, 2.0 * c
    if name == "crosshead_mass":
        m = float(params["crosshead_mass"])
        return 0.1 * m, 2.0 * m
    raise KeyError(name)


@dataclass(frozen=True)
class Derived:
    """A fit parameter that is a function of one model parameter (and fixed others).

    Attributes
    ----------
    name, unit, description
    target
        The model parameter it sets.
    to_target, from_target
        ``f(value, params) -> target value`` and its inverse.
    """

    name: str
    unit: str
    description: str
    target: str
    to_target: object
    from_target: object


DERIVED: dict[str, Derived] = {
    "rod_bending_stiffness": Derived(
        "rod_bending_stiffness", "N m^2",
        "piston-rod bending stiffness E I (sets rod_youngs_modulus = E I / (pi D^4 / 64))",
        "rod_youngs_modulus",
        lambda v, p: v / second_moment(p),
        lambda e, p: e * second_moment(p)),
}


@dataclass
class FitParameter:
    """One estimated quantity (module doc).

    Attributes
    ----------
    name
        Model parameter, derived name or nuisance name (``phase``, ``bias:a_y3 [m/s^2]``).
    unit
        SI unit.
    initial
        Starting value [SI].
    lower, upper
        Bounds [SI] (``±inf`` for unbounded nuisance parameters).
    kind
        ``"model"``, ``"derived"`` or ``"nuisance"``.
    role
        ``"target"``, ``"contact"`` or ``"inertia"`` (a model parameter fitted as nuisance, module doc).
    log
        Log transformation (bounded with ``lower > 0``).
    scale
        Scale of ``u`` for unbounded parameters.
    prior_sigma
        Standard deviation [SI] of a Gaussian prior centred on ``initial`` (module doc, "Prior");
        ``None``: no prior.
    """

    name: str
    unit: str
    initial: float
    lower: float
    upper: float
    kind: str = "model"
    role: str = "target"
    log: bool = False
    scale: float = 1.0
    description: str = ""
    prior_sigma: float | None = None

    @property
    def bounded(self) -> bool:
        return math.isfinite(self.lower) and math.isfinite(self.upper)

    def _T(self, x):
        return np.log(x) if self.log else x

    def _Tinv(self, y):
        return np.exp(y) if self.log else y

    def to_u(self, x: float) -> float:
        """Physical value -> optimiser coordinate ``u``."""
        if not self.bounded:
            return (x - self.initial) / self.scale
        a, b = self._T(self.lower), self._T(self.upper)
        return float((self._T(x) - a) / (b - a))

    def from_u(self, u: float) -> float:
        """Optimiser coordinate -> physical value."""
        if not self.bounded:
            return float(self.initial + self.scale * u)
        a, b = self._T(self.lower), self._T(self.upper)
        return float(self._Tinv(a + u * (b - a)))

    def dx_du(self, u: float) -> float:
        """Derivative of the physical value with respect to ``u``."""
        if not self.bounded:
            return self.scale
        a, b = self._T(self.lower), self._T(self.upper)
        return float((b - a) * (self.from_u(u) if self.log else 1.0))

    @property
    def u_bounds(self) -> tuple[float, float]:
        return (0.0, 1.0) if self.bounded else (-np.inf, np.inf)

    def describe(self) -> dict:
        out = {"role": self.role, "name": self.name, "unit": self.unit, "kind": self.kind, "initial": self.initial,
               "bounds": [self.lower, self.upper], "transform": "log" if self.log else "linear"}
        if self.prior_sigma is not None:
            out["prior"] = {"kind": "gaussian", "mean": self.initial, "sigma": self.prior_sigma}
        return out


def parse_bounds(items: Sequence[str] | None) -> dict[str, tuple[float, float]]:
    """``["subsidence=0:5e-4", ...]`` (``--bounds NAME=LO:HI``) -> ``{name: (lo, hi)}``."""
    out = {}
    for item in items or ():
        name, eq, rng = item.partition("=")
        lo, colon, hi = rng.partition(":")
        try:
            if not (eq and colon):
                raise ValueError
            lo_f, hi_f = float(lo), float(hi)
        except ValueError:
            raise UsageError(f"--bounds expects NAME=LO:HI, got {item!r}",
                             "for example --bounds subsidence=0:5e-4") from None
        if not lo_f < hi_f:
            raise UsageError(f"--bounds {item}: LO must be smaller than HI", "write NAME=LO:HI with LO < HI")
        out[name.strip()] = (lo_f, hi_f)
    return out


def parse_fit_names(text: str | Sequence[str] | None) -> list[str]:
    """``"subsidence,reciprocating_mass"`` -> a checked list of names (default :data:`DEFAULT_FIT`)."""
    if text is None:
        return list(DEFAULT_FIT)
    names = [n.strip() for n in (text.split(",") if isinstance(text, str) else text) if n.strip()]
    if not names:
        raise UsageError("--fit names no parameter", "for example --fit subsidence,reciprocating_mass")
    if len(set(names)) != len(names):
        raise UsageError(f"--fit {','.join(names)} names a parameter twice", "name each parameter once")
    for n in names:
        if n in DERIVED:
            continue
        s = SPECS.get(n)
        if s is None:
            close = difflib.get_close_matches(n, list(SPECS) + list(DERIVED), n=3, cutoff=0.5)
            raise UsageError(f"--fit: unknown parameter {n!r}",
                             ("did you mean " + " or ".join(map(repr, close)) + "?") if close else
                             "numeric parameters: " + ", ".join(k for k, v in SPECS.items() if v.kind == "float")
                             + ", " + ", ".join(DERIVED))
        if s.kind == "level":
            raise UsageError(f"--fit: {n!r} is a monitoring level (xh-report trend), not a model parameter",
                             "fit model parameters only, e.g. --fit subsidence")
        if s.kind != "float":
            raise UsageError(f"--fit: {n!r} is a switch ({s.kind}), not a numeric parameter",
                             "fit numeric parameters only; set switches with --set")
    if "rod_bending_stiffness" in names and "rod_youngs_modulus" in names:
        raise UsageError("--fit names both rod_bending_stiffness and rod_youngs_modulus",
                         "they are the same degree of freedom (E I = E pi D^4 / 64): fit one")
    return names


class ParameterVector:
    """The fitted parameters in order, and the mapping between ``u``, values and the model.

    Parameters
    ----------
    params
        Base :class:`~xh_dae.parameters.ParameterSet` (values of everything not fitted).
    names
        Fitted physical parameters (model or derived), see :func:`parse_fit_names`.
    bounds
        Overrides ``{name: (lo, hi)}`` (``--bounds``); others come from ``params.bounds``.
    initial
        Starting values ``{name: value}``; default: the parameter set's values.
    phase, biases, gains
        Add the nuisance phase, a bias for each channel in ``biases`` and a gain for each
        channel in ``gains``.
    gain_sigma
        Standard deviation of the gains' prior around 1 (module doc, "Prior"), within
        :data:`GAIN_SIGMA_RANGE`; ``None``: none.
    contact
        Model parameters among ``names`` fitted as nuisance: role ``"inertia"`` for those in
        :data:`INERTIA_NUISANCE`, ``"contact"`` for the others.
    phase_initial
        Starting phase [rad].
    bias_scales
        Channel -> scale of its bias (the channel's RMS).
    """

    def __init__(self, params, names: Sequence[str], bounds: Mapping | None = None,
                 initial: Mapping | None = None, phase: bool = False,
                 biases: Sequence[str] = (), phase_initial: float = 0.0,
                 bias_scales: Mapping | None = None, gains: Sequence[str] = (),
                 contact: Sequence[str] = (), gain_sigma: float | None = None):
        self.params = params
        bounds = dict(bounds or {})
        initial = dict(initial or {})
        unknown = [k for k in list(bounds) + list(initial) if k not in names]
        if unknown:
            raise UsageError(f"--bounds/initial values for parameter(s) that are not fitted: "
                             f"{', '.join(unknown)}", "add them to --fit or drop the option")
        self.items: list[FitParameter] = []
        for n in names:
            item = self._make(n, bounds.get(n), initial.get(n))
            if n in contact:
                item.role = "inertia" if n in INERTIA_NUISANCE else "contact"
            self.items.append(item)
        if phase:
            self.items.append(FitParameter(PHASE, "rad", float(phase_initial), -np.inf, np.inf,
                                           kind="nuisance", scale=0.1,
                                           description="crank angle at the first sample"))
        for ch in biases:
            s = float((bias_scales or {}).get(ch, 1.0)) or 1.0
            self.items.append(FitParameter(BIAS_PREFIX + ch, "m/s^2", 0.0, -np.inf, np.inf,
                                           kind="nuisance", scale=0.1 * s,
                                           description=f"sensor offset of {ch}"))
        if gains and gain_sigma is not None:
            gain_sigma = check_gain_sigma(gain_sigma)
        for ch in gains:
            self.items.append(FitParameter(GAIN_PREFIX + ch, "1", 1.0, -np.inf, np.inf,
                                           kind="nuisance", scale=0.1, prior_sigma=gain_sigma,
                                           description=f"sensor gain of {ch}"))
        # crosshead_mass follows reciprocating_mass unless given or fitted itself
        given = params.given()
        self.tie_crosshead = ("reciprocating_mass" in names and "crosshead_mass" not in names
                              and given.get("crosshead_mass") is None)

    def _make(self, name: str, bnd, init) -> FitParameter:
        p = self.params
        if name in DERIVED:
            dv = DERIVED[name]
            x0 = dv.from_target(p[dv.target], p) if init is None else float(init)
            if bnd is None and dv.target in p.bounds:
                lo, hi = p.bounds[dv.target]
                bnd = (dv.from_target(lo, p), dv.from_target(hi, p))
            unit, desc, positive, kind = dv.unit, dv.description, True, "derived"
        else:
            s = SPECS[name]
            x0 = float(p[name]) if init is None else float(init)
            if bnd is None:
                bnd = p.bounds.get(name)
            unit, desc, positive, kind = s.unit, s.description, s.positive, "model"
        if bnd is None:
            hint = f"give --bounds {name}=LO:HI or add {name} = [lo, hi] to the parameter set's [bounds]"
            if name in DERIVED:
                hint += f" (or bounds of {DERIVED[name].target})"
            raise UsageError(f"no bounds for the fitted parameter {name!r}", hint)
        lo, hi = float(bnd[0]), float(bnd[1])
        if positive and lo <= 0:
            lo_pos = hi * 1e-3
            raise ParameterError(f"bounds of {name!r} must be positive, got [{lo:g}, {hi:g}]",
                                 f"use e.g. --bounds {name}={lo_pos:g}:{hi:g}")
        if not lo <= x0 <= hi:
            raise UsageError(f"the initial value {x0:g} {unit} of {name!r} is outside its bounds "
                             f"[{lo:g}, {hi:g}]", f"widen the bounds (--bounds {name}=LO:HI) or start "
                             "from another value (--set NAME=VALUE)")
        return FitParameter(name, unit, x0, lo, hi, kind=kind, log=lo > 0, description=desc)

    # ------------------------------------------------------------------ access
    def __len__(self) -> int:
        return len(self.items)

    def __iter__(self):
        return iter(self.items)

    @property
    def names(self) -> list[str]:
        return [it.name for it in self.items]

    @property
    def targets(self) -> list[FitParameter]:
        """The physical parameters the user asked for (not nuisance, not contact nuisance)."""
        return [it for it in self.items if it.kind != "nuisance" and it.role == "target"]

    @property
    def physical(self) -> list[FitParameter]:
        """The model and derived parameters (not the nuisance ones)."""
        return [it for it in self.items if it.kind != "nuisance"]

    def index(self, name: str) -> int:
        return self.names.index(name)

    @property
    def has_phase(self) -> bool:
        return PHASE in self.names

    def u0(self) -> np.ndarray:
        """Optimiser coordinates of the initial values."""
        return np.array([it.to_u(it.initial) for it in self.items])

    def to_u(self, values: Mapping) -> np.ndarray:
        return np.array([it.to_u(float(values[it.name])) for it in self.items])

    def values(self, u) -> dict[str, float]:
        """``u`` -> ``{name: physical value}`` (all fitted parameters, nuisance included)."""
        return {it.name: it.from_u(float(ui)) for it, ui in zip(self.items, np.asarray(u, dtype=float))}

    def dx_du(self, u) -> np.ndarray:
        return np.array([it.dx_du(float(ui)) for it, ui in zip(self.items, np.asarray(u, dtype=float))])

    @property
    def u_bounds(self) -> tuple[np.ndarray, np.ndarray]:
        lo = np.array([it.u_bounds[0] for it in self.items])
        hi = np.array([it.u_bounds[1] for it in self.items])
        return lo, hi

    def model_overrides(self, values: Mapping) -> dict[str, float]:
        """Model parameter values for fitted ``values`` (derived -> target, ties applied)."""
        out: dict[str, float] = {}
        for it in self.items:
            if it.kind == "model":
                out[it.name] = float(values[it.name])
        for it in self.items:
            if it.kind == "derived":
                dv = DERIVED[it.name]
                out[dv.target] = float(dv.to_target(float(values[it.name]), self.params))
        if self.tie_crosshead:
            out["crosshead_mass"] = out["reciprocating_mass"]
        return out

    def parameter_set(self, values: Mapping):
        """The validated :class:`~xh_dae.parameters.ParameterSet` at fitted ``values``."""
        over = self.model_overrides(values)
        if self.tie_crosshead:
            over.pop("crosshead_mass")  # stays tied through the set's own rule
        return self.params.updated(over)

    def describe(self) -> list[dict]:
        return [it.describe() for it in self.items]
