"""Sensitivity of the jump angles to a swept parameter (``xh-report sensitivity``).

For a sweep of any numeric parameter k (the subsidence d by default) this module computes,
for every jump-angle branch θ_j(k) (:mod:`xh_dae.analysis.branches`):

* the jump angles, followed by continuity and named A, B, C, ... (at the parameter set's own
  value of k if it lies in the sweep — the letters of ``xh-report paper`` and of the paper's
  Fig 7 — else at the first sweep point);
* dθ_j/dk by automatic differentiation, from the implicit-function theorem on F_n(θ, k) = 0,
  dθ/dk = −(∂F_n/∂k)/(∂F_n/∂θ), with both partials from CasADi
  (:func:`xh_dae.analysis.jumps.jump_angles`);
* dθ_j/dk by central finite differences, (θ(k + h) − θ(k − h)) / 2h, and the relative
  difference |AD − FD| / max(|AD|, |FD|). The roots θ(k ± h) are refined to 1e-14 rad (the
  round-off floor of F_n) by bracketing around θ(k) ± |dθ/dk| h. **Step**: the central difference
  has truncation error ~ (h/δ)² where δ is the distance along k to the nearest fold (there
  θ ~ √|k* − k| and dθ/dk → ∞), and round-off error ~ 1e-14 rad / (h |dθ/dk|). So

      h = clip(η · min(|δ|, S),  η_min · S,  η · S),     η = 1e-4,  η_min = 1e-7,

  with δ estimated at each root from the fold normal form, δ ≈ F_θ² / (2 F_θθ F_k)
  (:func:`~xh_dae.analysis.branches.fold_offset`, second derivatives by CasADi), and S the
  scale of the sweep, max(|k|) over the sweep or its span. Away from folds h = 1e-4 S
  (5e-8 m for the default 0–0.5 mm sweep); next to a fold h shrinks with δ, so the relative
  difference stays ~1e-8 at the sweep point 4 µm before the C/D merge;
* every value of k where the number of jumps per revolution changes (births and deaths of
  branches): bracketed by multisection on the root count to 1e-10 relative and polished by
  Newton on the fold condition F_n = ∂F_n/∂θ = 0 (:func:`~xh_dae.analysis.branches.newton_fold`);
* the API 618 rod-load reversal (degrees of reversal, peak reverse load in % of the peak
  load) at every sweep point (:func:`xh_dae.physics.rodload.rod_load_sweep`, vectorised over
  the sweep; :func:`~xh_dae.physics.rodload.rod_load_reversal` is its one-value case);
* optionally a 2-D map over (k, k2): the jumps per revolution and one branch's angle.

Two ways to run the sweep
-------------------------
*Vectorised* (the quasi-static default): all sweep values in a few NumPy/CasADi calls, no
cluster (a 1 000-point sweep takes a fraction of a second). *Per point* (``per_point=True``,
and the only way for models that are not vectorised, such as the DAE): a picklable
**point function** ``point(params) -> dict`` is called once per sweep value through
:func:`xh_dae.parallel.PointRunner` — serially, on a local Dask cluster or on an existing one.
A point function returns (arrays of equal length, one entry per jump of the revolution):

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
                      signatures differ are flagged too (:func:`flag_neighbour_switches`)
``fd_resolution``     per jump: the smallest derivative the FD resolves [rad per unit of k];
                      the relative difference is taken against at least that over the target
``info``              a dict of solver statistics, kept per point (``SensitivityData.point_info``)

:func:`quasi_static_point` is the quasi-static implementation (used by ``--per-point`` to
check the path); the DAE's is :func:`xh_dae.reports.sensitivity_dae.dae_point` (``--model dae``,
options ``guide``, ``rod_modes``, ``cycles``, ``points_per_rev``, ``rtol``, ``atol`` through
``model_options``). Both are registered in :data:`POINT_MODELS`. A point that raises is recorded
as failed (status and error in the CSV) and the rest completes; births and deaths are then located
by multisection on the point function's root count, run through the same runner (for the DAE,
whose counts come from integrations: 2 points per round whatever the number of workers, to 1e-9
relative, and brackets within 1e-6 of each other merged, as the count flickers with the
integration error right at a fold).

Outputs (:meth:`SensitivityReport.write`): ``index.html`` (self-contained, images embedded),
``sensitivity.csv`` (one row per sweep point and branch), ``map2d.csv`` (2-D maps),
``fig_*.png``, ``summary.json``, ``params.toml``.
"""

from __future__ import annotations

import functools
import itertools
import logging
import math
import time
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from ..analysis.branches import (
    Branch,
    analyse_branches,
    classify_events,
    flagged_intervals,
    fn_second_partials,
    fold_guess,
    fold_offset,
    locate_count_changes,
    merge_noisy_brackets,
    newton_fold,
    sweep_pair_angle,
    track_branches,
)
from ..analysis.jumps import JumpAngles, jump_angles
from ..analysis.roots import refine_brackets
from ..errors import ParameterError, UsageError
from ..physics.forces import guide_normal_force
from ..physics.rodload import (  # rod_load_sweep lived here: importable from here too
    API618_MIN_REVERSAL_DEG,
    API618_MIN_REVERSE_PEAK_PERCENT,
    ROD_LOAD_FIELDS,
    rod_load_sweep,
)
from .paper import DEFAULT_SWEEP_MAX
from .sensitivity_dae import AD_FD_TARGET as DAE_AD_FD_TARGET
from .sensitivity_dae import dae_point

log = logging.getLogger(__name__)

TWO_PI = 2.0 * math.pi

#: root tolerance of every jump angle in the report [rad] (the round-off floor of F_n)
ROOT_XTOL = 1e-14
#: crank-angle grid of the root scan
GRID = 720
#: FD step factors (module doc)
FD_ETA, FD_ETA_MIN = 1e-4, 1e-7
#: acceptance threshold of the AD-vs-FD relative difference for the quasi-static model
AD_FD_TARGET = 1e-5
#: relative width of the count brackets of births/deaths (then polished by fold Newton)
EVENT_RTOL = 1e-10
#: for point models without a fold condition (the DAE, counts from integrations): the relative
#: width of the count brackets (about their noise band), and the distance below which brackets
#: are one event
EVENT_RTOL_INTEGRATED, EVENT_MERGE_RTOL = 1e-9, 1e-6
#: and the points per bracket and multisection round (trisection: 21 rounds of 2 runs from 5 % to 1e-9)
EVENT_SPLIT_INTEGRATED = 2
#: default number of sweep points (1-D) and of points of the second parameter (2-D)
DEFAULT_N, DEFAULT_N2 = 101, 41
#: half-widths tried for a default range around the nominal value (first valid one wins)
DEFAULT_FRACTIONS = (0.5, 0.2, 0.1, 0.05)
#: angle window of the "zoom near 180°" figure [deg]
ZOOM_WINDOW_DEG = (150.0, 210.0)
#: models of --model
MODELS = ("quasi-static", "dae")


# ============================================================================ sweep ranges
@dataclass(frozen=True)
class SweepRange:
    """``n`` evenly spaced values from ``lo`` to ``hi`` (inclusive) [SI unit of the parameter]."""

    lo: float
    hi: float
    n: int

    @property
    def values(self) -> np.ndarray:
        """The sweep values."""
        return np.linspace(self.lo, self.hi, self.n)

    @property
    def text(self) -> str:
        """``"LO:HI:N"`` as accepted by :func:`parse_range`."""
        return f"{self.lo:.17g}:{self.hi:.17g}:{self.n}"


def parse_range(text: str, option: str = "--range", default_n: int = DEFAULT_N) -> SweepRange:
    """Parse ``LO:HI:N`` (or ``LO:HI``, N = ``default_n``) into a :class:`SweepRange`.

    Raises
    ------
    UsageError
        Not three (or two) fields, not numbers, LO ≥ HI, N < 2 or N > 100 000.
    """
    parts = [t.strip() for t in str(text).split(":")]
    example = f"for example {option} 0:5e-4:101 (LO:HI:N, SI units)"
    if len(parts) not in (2, 3):
        raise UsageError(f"{option} {text!r}: expected LO:HI:N", example)
    try:
        lo, hi = float(parts[0]), float(parts[1])
    except ValueError:
        raise UsageError(f"{option} {text!r}: LO and HI must be numbers", example) from None
    try:
        n = int(parts[2]) if len(parts) == 3 else int(default_n)
    except ValueError:
        raise UsageError(f"{option} {text!r}: N must be an integer", example) from None
    if not (math.isfinite(lo) and math.isfinite(hi)) or not lo < hi:
        raise UsageError(f"{option} {text!r}: need finite LO < HI", example)
    if not 2 <= n <= 100_000:
        raise UsageError(f"{option} {text!r}: N = {n} must be between 2 and 100000", example)
    return SweepRange(lo, hi, n)


def sweepable_parameters() -> list[str]:
    """Names of the numeric parameters (those a sweep may vary)."""
    from ..parameters import SPECS

    return [n for n, s in SPECS.items() if s.kind == "float"]


def check_param(name: str, option: str = "--param"):
    """The :class:`~xh_dae.parameters.ParameterSpec` of a sweepable parameter.

    Raises
    ------
    ParameterError
        Unknown name (with close matches).
    UsageError
        A switch or a choice, which cannot be swept.
    """
    from ..parameters import spec

    s = spec(name)
    if s.kind != "float":
        raise UsageError(f"{option} {name}: {name!r} is a {s.kind} switch, not a number, and cannot be swept",
                         "sweep one of: " + ", ".join(sweepable_parameters()))
    return s


def pin_ties(params, names) -> tuple[object, list[str]]:
    """Fix optional parameters that follow a swept one by default at their nominal values.

    ``crank_end_clearance_length`` follows ``clearance_length`` and ``crosshead_mass`` follows
    ``reciprocating_mass`` unless given. A sweep of the leader moves only the leader (the
    derivative dθ/dk is a partial derivative), so the follower is set explicitly.

    Returns
    -------
    (ParameterSet, notes)
        The set with the followers pinned, and one sentence per pinned parameter.
    """
    from ..parameters import SPECS
    from ..parameters.set import TIED_DEFAULTS

    given = params.given()
    pins = {dep: params[dep] for dep, src in TIED_DEFAULTS.items()
            if src in names and given.get(dep) is None and dep not in names}
    notes = [f"{dep} is held at its nominal value {v:g} {SPECS[dep].unit} while {TIED_DEFAULTS[dep]} is swept "
             f"(by default it follows {TIED_DEFAULTS[dep]}; set it with --set to change it)"
             for dep, v in pins.items()]
    return (params.updated(pins) if pins else params), notes


def _fmt_value(v: float, unit: str) -> str:
    return f"{v:.6g} {unit}".strip() if unit not in ("", "-") else f"{v:.6g}"


def validate_values(params, param: str, values, option: str = "--range", param2: str | None = None,
                    values2=None) -> None:
    """Check that every sweep value (every pair, for a 2-D map) gives a valid parameter set.

    Raises
    ------
    ParameterError
        Naming how many values fail, the first one and why, and the valid part of the range.
    """
    from ..parameters import spec

    vals = np.asarray(values, dtype=float)
    grid = [(float(v), None) for v in vals] if param2 is None else \
        [(float(v), float(w)) for w in np.asarray(values2, dtype=float) for v in vals]
    bad, first = [], None
    for v, w in grid:
        upd = {param: v} if w is None else {param: v, param2: w}
        try:
            params.updated(upd)
        except ParameterError as e:
            bad.append((v, w))
            if first is None:
                first = (v, w, e.message)
    if not bad:
        return
    v, w, msg = first
    u = spec(param).unit
    where = f"{param} = {_fmt_value(v, u)}" + ("" if w is None else f", {param2} = {_fmt_value(w, spec(param2).unit)}")
    ok = [x for x in vals if all(x != b[0] for b in bad)] if param2 is None else []
    hint = (f"valid values of this sweep lie in [{_fmt_value(min(ok), '')}, {_fmt_value(max(ok), u)}]; "
            f"narrow {option}" if ok
            else f"choose {option} LO:HI:N inside the valid range of {param}")
    raise ParameterError(f"{option}: {len(bad)} of {len(grid)} sweep values give an invalid parameter set; "
                         f"the first, {where}: {msg}", hint)


def default_range(params, param: str, n: int = DEFAULT_N) -> tuple[SweepRange, str]:
    """The sweep used when ``--range`` is not given, and a sentence saying what it is.

    Subsidence: 0 to 0.5 mm (the paper report's Fig 8(b) sweep). Any other parameter:
    ±50 % of its nominal value, or ±20 %, ±10 %, ±5 % if the wider range leaves the valid
    parameter space (locked mechanism, discharge ≤ suction, m ≤ 1, ...).

    Raises
    ------
    UsageError
        If the nominal value is 0 (no relative range), or no candidate range is valid.
    """
    from ..parameters import spec

    if param == "subsidence":
        return SweepRange(0.0, DEFAULT_SWEEP_MAX, n), f"0 to {DEFAULT_SWEEP_MAX * 1e3:g} mm (default)"
    nominal = float(params[param])
    u = spec(param).unit
    if nominal == 0.0:
        raise UsageError(f"{param} is 0 in this parameter set, so there is no default ±50 % range",
                         f"give --range LO:HI:N for {param} [{u}]")
    for frac in DEFAULT_FRACTIONS:
        r = SweepRange(*sorted((nominal * (1 - frac), nominal * (1 + frac))), n)
        try:
            validate_values(params, param, r.values)
        except ParameterError:
            continue
        return r, f"±{frac * 100:g} % of the nominal {_fmt_value(nominal, u)} (default)"
    raise UsageError(f"no default range around {param} = {_fmt_value(nominal, u)} gives valid parameter sets",
                     f"give --range LO:HI:N for {param}")


def sweep_scale(values) -> float:
    """Scale S of a sweep for FD steps: max(max |k|, span), or 1 if both are 0."""
    v = np.asarray(values, dtype=float)
    s = max(float(np.max(np.abs(v))), float(np.ptp(v)) if v.size > 1 else 0.0)
    return s if s > 0 else 1.0


# ============================================================================ FD
def fd_steps(offset, scale: float) -> np.ndarray:
    """Central-difference steps h = clip(η min(|δ|, S), η_min S, η S) (module doc).

    Parameters
    ----------
    offset
        Signed distance δ to the nearest fold along k at each root (±inf: none).
    scale
        The sweep scale S.
    """
    d = np.abs(np.asarray(offset, dtype=float))
    return np.clip(FD_ETA * np.minimum(d, scale), FD_ETA_MIN * scale, FD_ETA * scale)


def fd_sensitivity(p, param: str, jumps: JumpAngles, scale: float, xtol: float = ROOT_XTOL
                   ) -> tuple[np.ndarray, np.ndarray]:
    """dθ/dk of every jump by central finite differences of its root, vectorised.

    For each root θ at k, the roots at k ± h are found by bracketing [θ ± h dθ/dk − w, ...]
    with half-width w = 2 |dθ/dk| h (+1e-12 rad; widened tenfold up to three times if F_n does
    not change sign across it) and refined to ``xtol`` by :func:`~xh_dae.analysis.roots.refine_brackets`.

    Returns
    -------
    (fd, h)
        FD derivative [rad per unit of k] (NaN where no bracket was found) and step [unit of k].
    """
    th, dt = jumps.theta, jumps.dtheta_dk
    kv = jumps.values[jumps.index]
    if th.size == 0:
        return np.zeros(0), np.zeros(0)
    off = fold_offset(th, p, param, kv, partials=fn_second_partials(th, p, param, kv))
    h = fd_steps(off, scale)
    s = np.where(np.isfinite(dt), dt, 0.0)
    roots = []
    for sign in (1.0, -1.0):
        k2 = kv + sign * h
        centre = th + sign * s * h
        w = 2.0 * np.abs(s) * h + 1e-12
        a, b = centre - w, centre + w
        fn = lambda t, kk=k2: guide_normal_force(t, {**dict(p), param: kk})  # noqa: E731
        fa, fb = fn(a), fn(b)
        for _ in range(3):
            bad = fa * fb > 0
            if not bad.any():
                break
            w = np.where(bad, 10.0 * w, w)
            a, b = np.where(bad, centre - w, a), np.where(bad, centre + w, b)
            fa, fb = np.where(bad, fn(a), fa), np.where(bad, fn(b), fb)
        good = fa * fb <= 0
        r = np.full(th.shape, np.nan)
        if good.any():
            gi = np.nonzero(good)[0]
            root, _ = refine_brackets(lambda t, i: guide_normal_force(t, {**dict(p), param: k2[gi[i]]}),
                                      a[gi], b[gi], fa[gi], fb[gi], xtol=xtol)
            r[gi] = root
        roots.append(r)
    return (roots[0] - roots[1]) / (2.0 * h), h


def relative_difference(a, b, floor: float = 0.0) -> np.ndarray:
    """|a − b| / max(|a|, |b|, floor) element-wise (0 where the denominator is 0, NaN where a or b is NaN).

    ``floor`` (default 0) is the magnitude below which a derivative counts as zero (so that two
    derivatives that are both zero up to noise do not give a relative difference of order 1).
    """
    a, b = np.asarray(a, dtype=float), np.asarray(b, dtype=float)
    den = np.maximum(np.maximum(np.abs(a), np.abs(b)), floor)
    with np.errstate(divide="ignore", invalid="ignore"):
        r = np.abs(a - b) / den
    return np.where(den == 0, 0.0, r)


# ============================================================================ point functions
def quasi_static_point(params, param: str = "subsidence", fd_scale: float | None = None, fd: bool = True) -> dict:
    """The quasi-static model at one sweep point, in the point-function protocol (module doc).

    Parameters
    ----------
    params
        The parameter set of this sweep point (``params[param]`` is the sweep value).
    param
        The swept parameter k (for dθ/dk).
    fd_scale
        Sweep scale S of the FD step (:func:`sweep_scale`); default ``|k|`` or 1.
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


#: model name -> point function ``(params, param, fd_scale, fd, **options) -> dict``, and whether it is ready.
#: The DAE's (:func:`xh_dae.reports.sensitivity_dae.dae_point`) takes the options guide, rod_modes, cycles,
#: points_per_rev, rtol, atol.
POINT_MODELS: dict[str, tuple[Callable, bool]] = {
    "quasi-static": (quasi_static_point, True),
    "dae": (dae_point, True),
}


def point_function(model: str, param: str, fd_scale: float, fd: bool = True, **options) -> Callable:
    """The picklable point function ``point(params) -> dict`` of ``model`` for sweeping ``param``.

    Parameters
    ----------
    options
        Model options passed on to the point function (the DAE's ``guide``, ``rod_modes``, ...).

    Raises
    ------
    UsageError
        Unknown model, or a model that is not available.
    """
    if model not in POINT_MODELS:
        raise UsageError(f"--model {model}: unknown model", "use one of: " + ", ".join(POINT_MODELS))
    fn, ready = POINT_MODELS[model]
    if not ready:
        raise UsageError(f"--model {model} is not available yet: the DAE model is still being built, so "
                         "its sweep point function is not registered",
                         "use --model quasi-static (the default) for now")
    return functools.partial(fn, param=param, fd_scale=fd_scale, fd=fd, **options)


# ============================================================================ data
@dataclass
class Map2D:
    """A 2-D sweep over (param, param2).

    Attributes
    ----------
    param2, unit2
        The second parameter and its SI unit.
    values2
        Its sweep values.
    counts
        Jumps per revolution, shape (len(values2), len(values)); −1 where a point failed.
    theta
        Angle [rad] of branch ``letter`` (unwrapped along each row), NaN where it does not exist.
    letter
        The branch shown.
    letters
        Every branch letter that occurs in the map.
    errors
        (i2, i1, message) of failed points.
    """

    param2: str
    unit2: str
    values2: np.ndarray
    counts: np.ndarray
    theta: np.ndarray
    letter: str
    letters: list
    errors: list = field(default_factory=list)


@dataclass
class SensitivityData:
    """Everything the sensitivity report shows (SI units, angles in rad).

    Attributes
    ----------
    params
        The parameter set (followers of the swept parameters pinned, see :func:`pin_ties`).
    param, unit
        Swept parameter and its SI unit.
    values
        Sweep values (increasing).
    model
        ``"quasi-static"`` (or another registered point model).
    how
        ``"vectorised"`` or ``"per point"``.
    jumps
        Jump angles over the sweep (flat arrays; failed points have none).
    fd, fd_step, rel
        Per jump: FD derivative [rad/unit], its step [unit], relative difference to AD [-].
    ok, errors, seconds
        Per sweep point: computed?, error message, wall time [s] (NaN when vectorised).
    branches, events
        :class:`~xh_dae.analysis.branches.Branch` list and births/deaths.
    ref
        Sweep index where the branches were named.
    rod_load
        Field -> array over the sweep points (:func:`rod_load_sweep`).
    map2d
        The 2-D map, or ``None``.
    runner
        Where the points ran (:meth:`~xh_dae.parallel.PointRunner.describe`).
    notes
        Sentences about choices made (pinned parameters, default ranges, naming point).
    timings
        Stage -> seconds.
    near_switch, switch_reason
        Per jump: flagged as near a switch (a birth/death or a change of the event sequence; shown,
        but excluded from the AD-vs-FD target) and why. Only point models that report switches
        (the DAE) set them; then :attr:`flags_switches` is True.
    point_info
        Per sweep point: the point function's ``info`` dict (solver statistics), or ``None``.
    model_options
        Options of the point model (the DAE's guide, rod modes, ...).
    rel_floor
        Per jump: the floor of the denominator of ``rel`` [rad per unit of k], the FD's resolution
        divided by the target (point models that report ``fd_resolution``, the DAE; else 0): a
        derivative smaller than that cannot be checked to the target by this FD (e.g. a jump in the
        suction phase does not depend on the discharge pressure: both derivatives are then noise).
    """

    params: object
    param: str
    unit: str
    values: np.ndarray
    model: str
    how: str
    jumps: JumpAngles
    fd: np.ndarray
    fd_step: np.ndarray
    rel: np.ndarray
    ok: np.ndarray
    errors: list
    seconds: np.ndarray
    branches: list
    events: list
    ref: int
    rod_load: dict
    map2d: Map2D | None = None
    runner: dict = field(default_factory=dict)
    notes: list = field(default_factory=list)
    timings: dict = field(default_factory=dict)
    range_text: str = ""
    near_switch: np.ndarray | None = None
    switch_reason: list = field(default_factory=list)
    point_info: list = field(default_factory=list)
    model_options: dict = field(default_factory=dict)
    flags_switches: bool = False
    rel_floor: np.ndarray | None = None

    def __post_init__(self):
        n = self.jumps.theta.size
        if self.near_switch is None:
            self.near_switch = np.zeros(n, dtype=bool)
        if not self.switch_reason:
            self.switch_reason = [""] * n
        if self.rel_floor is None:
            self.rel_floor = np.zeros(n)

    @property
    def target(self) -> float:
        """The AD-vs-FD acceptance threshold of this model."""
        return AD_FD_TARGET if self.model == "quasi-static" else DAE_AD_FD_TARGET

    @property
    def counts(self) -> np.ndarray:
        """Jumps per revolution per sweep point (−1 where the point failed)."""
        return np.where(self.ok, self.jumps.counts, -1)

    def branch_arrays(self, br: Branch) -> dict:
        """AD, FD, step and relative difference along one branch (arrays like ``br.k``)."""
        j = br.jump
        return {"ad": self.jumps.dtheta_dk[j], "fd": self.fd[j], "h": self.fd_step[j], "rel": self.rel[j]}

    def max_rel_diff(self) -> dict:
        """Largest AD-vs-FD relative difference over all jumps not flagged near a switch, and where.

        For point models that flag switches also ``n_near_switch`` and ``max_incl_near_switch``.
        """
        r = np.where(self.near_switch, np.nan, self.rel)
        extra = {}
        if self.flags_switches:
            allr = self.rel[np.isfinite(self.rel)]
            extra = {"n_near_switch": int(self.near_switch.sum()),
                     "max_incl_near_switch": float(allr.max()) if allr.size else math.nan}
        if r.size == 0 or not np.isfinite(r).any():
            return {"max": math.nan, "branch": None, "value": None, "n_compared": 0, **extra}
        i = int(np.nanargmax(r))
        letter = next((br.letter for br in self.branches if i in set(br.jump.tolist())), None)
        return {"max": float(r[i]), "branch": letter, "value": float(self.values[self.jumps.index[i]]),
                "n_compared": int(np.isfinite(r).sum()), "n_jumps": int(r.size), **extra}


def _ref_index(values, nominal: float, name_at: str) -> int:
    v = np.asarray(values, dtype=float)
    if name_at == "nominal" and v.size and v[0] <= nominal <= v[-1]:
        return int(np.argmin(np.abs(v - nominal)))
    return 0


def _assemble(param: str, values, results) -> tuple[JumpAngles, dict]:
    """Flat :class:`JumpAngles` (and FD, rod load, status) from per-point results."""
    vals = np.asarray(values, dtype=float)
    cols = {n: [] for n in ("index", "theta", "direction", "F_n", "dtheta_dk", "fd", "h", "res", "near")}
    has_res = False
    reasons: list = []
    signatures: list = [None] * vals.size
    info: list = [None] * vals.size
    flags = False
    ok = np.zeros(vals.size, dtype=bool)
    errors: list = [None] * vals.size
    seconds = np.full(vals.size, np.nan)
    rl = {f: np.full(vals.size, np.nan) for f in ROD_LOAD_FIELDS}
    for i, r in enumerate(results):
        seconds[i] = r.seconds
        if not r.ok:
            errors[i] = r.error
            continue
        v = r.value
        try:
            th = np.asarray(v["theta"], dtype=float).ravel()
            n = th.size
            o = np.argsort(np.mod(th, TWO_PI), kind="stable")

            def get(key, default=np.nan, v=v, n=n, o=o):
                x = v.get(key)
                return np.full(n, default, dtype=float) if x is None else np.asarray(x, dtype=float).ravel()[o]

            cols["index"].append(np.full(n, i, dtype=int))
            cols["theta"].append(np.mod(th[o], TWO_PI))
            cols["direction"].append(np.asarray(v["direction"], dtype=int).ravel()[o])
            cols["F_n"].append(get("F_n"))
            cols["dtheta_dk"].append(get("dtheta_dk"))
            cols["fd"].append(get("dtheta_dk_fd"))
            cols["h"].append(get("fd_step"))
            cols["res"].append(get("fd_resolution", 0.0))
            has_res = has_res or v.get("fd_resolution") is not None
            near = v.get("near_switch")
            flags = flags or near is not None or v.get("switch_signature") is not None
            cols["near"].append(np.zeros(n, dtype=bool) if near is None else np.asarray(near, dtype=bool).ravel()[o])
            why = v.get("switch_reason") or [""] * n
            reasons += [str(why[m]) for m in o]
            signatures[i] = v.get("switch_signature")
            info[i] = v.get("info")
            for f in ROD_LOAD_FIELDS:
                x = (v.get("rod_load") or {}).get(f)
                rl[f][i] = np.nan if x is None else float(x)
            ok[i] = True
        except (KeyError, TypeError, ValueError) as e:
            errors[i] = f"bad point result: {type(e).__name__}: {e}"
    cat = {k: (np.concatenate(x) if x else np.zeros(0, dtype=int if k in ("index", "direction") else float))
           for k, x in cols.items()}
    j = JumpAngles(param, vals, cat["index"].astype(int), cat["theta"], cat["direction"].astype(int), cat["F_n"],
                   cat["dtheta_dk"], np.full(cat["theta"].size, np.nan))
    return j, {"fd": cat["fd"], "h": cat["h"], "ok": ok, "errors": errors, "seconds": seconds, "rod_load": rl,
               "near_switch": cat["near"].astype(bool), "switch_reason": reasons, "signatures": signatures,
               "info": info, "flags": flags, **({"fd_resolution": cat["res"]} if has_res else {})}


def flag_neighbour_switches(jumps: JumpAngles, ok, signatures, near, reasons, param: str, unit: str) -> None:
    """Flag the jumps of every pair of neighbouring valid sweep points whose event sequences differ.

    Between such points a birth/death of jumps or a change of the impact sequence happens, where
    dθ/dk varies without bound or θ itself jumps; ``near`` and ``reasons`` (per jump) are updated
    in place.
    """
    idx = [int(i) for i in np.nonzero(ok)[0]]
    starts = np.searchsorted(jumps.index, np.arange(len(jumps.values) + 1))
    vals = jumps.values
    for a, b in itertools.pairwise(idx):
        if signatures[a] is None or signatures[b] is None or signatures[a] == signatures[b]:
            continue
        for here, there in ((a, b), (b, a)):
            why = (f"the event sequence changes between {param} = {vals[here]:.6g} and {vals[there]:.6g} {unit} "
                   "(a birth/death or a change of the impact sequence within one sweep step)").replace(" -)", ")")
            for m in range(starts[here], starts[here + 1]):
                near[m] = True
                reasons[m] = "; ".join(x for x in (reasons[m], why) if x)


def qs_path(point, model: str) -> bool:
    """True if the sweep runs the built-in quasi-static point function."""
    return point is None and model == "quasi-static"


def _count_via_points(runner, count_point, base, param):
    """count_fn(values) for :func:`locate_count_changes` that evaluates points through ``runner``."""
    def count(x):
        items, pos = [], []
        out = np.full(len(x), -1, dtype=int)
        for i, v in enumerate(x):
            try:
                items.append(base.updated({param: float(v)}))
                pos.append(i)
            except ParameterError:
                pass
        for i, r in zip(pos, runner.map(count_point, items)):
            if r.ok:
                out[i] = len(np.asarray(r.value["theta"]).ravel())
        return out
    return count


def compute_sensitivity(params, param: str = "subsidence", values=None, *, model: str = "quasi-static",
                        per_point: bool = False, point: Callable | None = None, count_point: Callable | None = None,
                        workers: int | None = None, scheduler=None, runner=None, progress=None,
                        param2: str | None = None, values2=None, branch: str = "A",
                        name_at: str = "nominal", range_text: str = "", model_options: dict | None = None
                        ) -> SensitivityData:
    """Compute the sensitivity report's numbers for a sweep of ``param`` (module doc).

    Parameters
    ----------
    params
        A validated :class:`~xh_dae.parameters.ParameterSet`.
    param
        The swept numeric parameter.
    values
        Sweep values (sorted here; default :func:`default_range`).
    model
        A key of :data:`POINT_MODELS`: ``"quasi-static"`` (vectorised unless ``per_point``) or
        ``"dae"`` (always point by point, with ``model_options``); any other name raises
        :class:`~xh_dae.errors.UsageError`.
    per_point
        Run the quasi-static model point by point through the parallel runner (the DAE's path)
        instead of vectorised.
    point, count_point
        A custom point function ``point(params) -> dict`` (implies per point), and the one used
        to count roots while locating births/deaths (default ``point``).
    workers, scheduler, runner
        Where per-point work runs (:class:`~xh_dae.parallel.PointRunner`); a given ``runner`` is
        used as is and not closed. Ignored for the vectorised sweep.
    progress
        ``progress(done, total)`` for the per-point sweep and the 2-D map rows.
    param2, values2
        Second parameter and its values for a 2-D map (``None``: no map).
    branch
        Letter of the branch whose angle the 2-D map shows.
    name_at
        ``"nominal"``: name the branches at the sweep value nearest the parameter set's own value
        (if inside the sweep); ``"first"``: at the first sweep point.
    range_text
        How the range was chosen (shown in the report).
    model_options
        Options of the point model (``model="dae"``: ``guide``, ``rod_modes``, ``cycles``,
        ``points_per_rev``, ``rtol``, ``atol``; see :func:`~xh_dae.reports.sensitivity_dae.dae_point`).

    Returns
    -------
    SensitivityData

    Raises
    ------
    ParameterError, UsageError
        Invalid sweep values, unknown/unsweepable parameter, unavailable model.
    """
    from ..parallel import PointRunner

    t_all = time.perf_counter()
    spec = check_param(param)
    if param2 is not None:
        check_param(param2, "--param2")
        if param2 == param:
            raise UsageError(f"--param2 {param2} is the same as --param", "choose a different second parameter")
    if name_at not in ("nominal", "first"):
        raise UsageError(f"name_at={name_at!r} must be 'nominal' or 'first'")
    options = dict(model_options or {})
    if point is None:
        point_function(model, param, 1.0)  # raises for an unknown or unavailable model
        if model == "dae":
            from .sensitivity_dae import check_options

            check_options(**options)
    base, notes = pin_ties(params, [param] + ([param2] if param2 else []))
    if values is None:
        r, txt = default_range(base, param)
        values, range_text = r.values, range_text or txt
    vals = np.unique(np.asarray(values, dtype=float))
    validate_values(base, param, vals)
    if param2 is not None:
        if values2 is None:
            r2, txt2 = default_range(base, param2, DEFAULT_N2)
            values2 = r2.values
            notes.append(f"Range of {param2}: {txt2}.")
        values2 = np.unique(np.asarray(values2, dtype=float))
        validate_values(base, param2, values2, "--range2")
        validate_values(base, param, vals, "--range2", param2, values2)
    scale = sweep_scale(vals)
    ref = _ref_index(vals, float(base[param]), name_at)
    nominal_in = vals[0] <= float(base[param]) <= vals[-1]
    notes.append(f"Branches are named A, B, C, ... in order of crank angle from 0° at {param} = "
                 f"{_fmt_value(vals[ref], spec.unit)}"
                 + (" (the sweep value nearest the parameter set's own value, so the letters are those of "
                    "xh-report paper and the paper's Fig 7)" if name_at == "nominal" and nominal_in
                    else " (the first sweep point)")
                 + "; each keeps its letter along the sweep, and branches born later take the next letters.")
    timings = {}
    vectorised = point is None and model == "quasi-static" and not per_point
    own_runner = runner is None and not vectorised
    if own_runner:
        runner = PointRunner(workers, scheduler)
    try:
        t0 = time.perf_counter()
        if vectorised:
            if workers is not None or scheduler is not None:
                log.info("the quasi-static sweep is vectorised and runs in this process; --workers/--scheduler "
                         "apply to per-point models (--model dae, --per-point)")
            j = jump_angles(base, vals, param, grid=GRID, xtol=ROOT_XTOL)
            timings["jumps_s"] = time.perf_counter() - t0
            t1 = time.perf_counter()
            fd, h = fd_sensitivity(base, param, j, scale)
            timings["fd_s"] = time.perf_counter() - t1
            t1 = time.perf_counter()
            ana = analyse_branches(base, vals, param, ref=ref, rtol=EVENT_RTOL, xtol=ROOT_XTOL, grid=GRID, jumps=j)
            timings["branches_events_s"] = time.perf_counter() - t1
            t1 = time.perf_counter()
            rl = rod_load_sweep(base, param, vals)
            timings["rod_load_s"] = time.perf_counter() - t1
            ok = np.ones(vals.size, dtype=bool)
            errors, seconds = [None] * vals.size, np.full(vals.size, np.nan)
            branches, events = ana.branches, ana.events
            how, run_info = "vectorised", {"mode": "vectorised (this process, no cluster)", "workers": 1}
            near, reasons, extra = None, [], {"info": [], "flags": False}
        else:
            fn = point if point is not None else point_function(model, param, scale, **options)
            cfn = count_point if count_point is not None else \
                (point if point is not None else point_function(model, param, scale, fd=False, **options))
            items = [base.updated({param: float(v)}) for v in vals]
            res = runner.map(fn, items, progress)
            timings["points_s"] = time.perf_counter() - t0
            j, extra = _assemble(param, vals, res)
            fd, h, ok, errors, seconds, rl = (extra[k] for k in ("fd", "h", "ok", "errors", "seconds", "rod_load"))
            near, reasons = extra["near_switch"], extra["switch_reason"]
            if extra["flags"]:
                flag_neighbour_switches(j, ok, extra["signatures"], near, reasons, param, spec.unit)
            if not ok.any():
                raise ParameterError(f"every one of the {vals.size} sweep points failed; the first: {errors[0]}",
                                     "run with -v for the traceback of a failed point")
            if not ok[ref]:
                ref = int(np.nonzero(ok)[0][0])
            t1 = time.perf_counter()
            branches = track_branches(j, ref=ref, valid=ok)
            idx = np.nonzero(ok)[0]
            cnt = j.counts[idx]
            extra_iv = flagged_intervals(branches, j.counts, ok)
            qs = point is None and model == "quasi-static"  # the fold condition is known for this model
            fold = (lambda t0_, k0_: newton_fold(base, param, t0_, k0_)) if qs else None
            # quasi-static counts are cheap (vectorised): many points per round; a DAE count is one
            # simulation: few per round, and as many whatever the workers, so that the result is too
            brackets = locate_count_changes(_count_via_points(runner, cfn, base, param), vals[idx], cnt,
                                            rtol=EVENT_RTOL if qs else EVENT_RTOL_INTEGRATED,
                                            n_split=max(8, 2 * runner.n_workers) if qs else EVENT_SPLIT_INTEGRATED,
                                            extra=extra_iv,
                                            index=idx, guess=fold_guess(base, param, j, fold) if qs else None)
            if not qs:  # counts from integrations flicker at a fold: one change per cluster of brackets
                brackets = merge_noisy_brackets(brackets, EVENT_MERGE_RTOL, scale=1e-3 * float(np.ptp(vals)))
            events = classify_events(brackets, branches, vals, fold=fold, pair_angle=sweep_pair_angle(j))
            timings["branches_events_s"] = time.perf_counter() - t1
            how, run_info = "per point", runner.describe()
            n_bad = int((~ok).sum())
            if n_bad:
                log.warning("%d of %d sweep points failed (recorded in the CSV); first: %s", n_bad, vals.size,
                            next(e for e in errors if e))
        # per-point models with a noisy FD (the DAE) report its resolution: smaller derivatives
        # cannot be checked to the target
        floor = extra["fd_resolution"] / (AD_FD_TARGET if model == "quasi-static" else DAE_AD_FD_TARGET) \
            if "fd_resolution" in extra else np.zeros(j.theta.size)
        rel = relative_difference(j.dtheta_dk, fd, floor)
        data = SensitivityData(base, param, spec.unit, vals, model, how, j, fd, h, rel, ok, errors, seconds,
                               branches, events, ref, rl, None, run_info, notes, timings, range_text,
                               near_switch=near, switch_reason=reasons, point_info=extra["info"],
                               model_options=options, flags_switches=extra["flags"], rel_floor=floor)
        if param2 is not None:
            t1 = time.perf_counter()
            data.map2d = compute_map2d(data, param2, values2, branch,
                                       runner=None if vectorised else runner, progress=progress, model=model,
                                       point=count_point or point, model_options=options)
            timings["map2d_s"] = time.perf_counter() - t1
    finally:
        if own_runner:
            runner.close()
    timings["total_s"] = time.perf_counter() - t_all
    return data


def compute_map2d(data: SensitivityData, param2: str, values2, letter: str = "A", runner=None, progress=None,
                  model: str = "quasi-static", point: Callable | None = None, model_options: dict | None = None
                  ) -> Map2D:
    """The 2-D map over (data.param, param2): jumps per revolution and the angle of one branch.

    Names are carried over consistently: the jumps along param2 at the naming value of the 1-D
    sweep (``data.values[data.ref]``) are tracked from the parameter set's own value of param2
    (or the first) and keep the 1-D sweep's letters there; each row of constant param2 is then
    tracked along ``data.param`` starting from those names.

    Parameters
    ----------
    runner
        Run the grid points through this :class:`~xh_dae.parallel.PointRunner` (per-point
        models) instead of vectorised quasi-static rows.

    Raises
    ------
    UsageError
        If branch ``letter`` does not occur anywhere in the map.
    """
    from ..parameters import spec as _spec

    p, param, vals = data.params, data.param, data.values
    v2 = np.asarray(values2, dtype=float)
    n1, n2 = vals.size, v2.size
    ref1 = data.ref
    ref2 = _ref_index(v2, float(p[param2]), "nominal")
    errors: list = []

    if runner is None:
        def row_jumps(i2):
            return jump_angles(p.updated({param2: float(v2[i2])}), vals, param, grid=GRID, xtol=1e-12), \
                np.ones(n1, dtype=bool)
        col = jump_angles(p.updated({param: float(vals[ref1])}), v2, param2, grid=GRID, xtol=1e-12)
        col_ok = np.ones(n2, dtype=bool)
    else:
        fn = point if point is not None else point_function(model, param, 1.0, fd=False, **(model_options or {}))
        grid_items = [p.updated({param: float(a), param2: float(b)}) for b in v2 for a in vals]
        res = runner.map(fn, grid_items, progress)
        rows = []
        for i2 in range(n2):
            jr, ex = _assemble(param, vals, res[i2 * n1:(i2 + 1) * n1])
            rows.append((jr, ex["ok"]))
            errors += [(i2, i1, e) for i1, e in enumerate(ex["errors"]) if e]
        col, ex = _assemble(param2, v2, [res[i2 * n1 + ref1] for i2 in range(n2)])
        col_ok = ex["ok"]

        def row_jumps(i2):
            return rows[i2]

    # names at the naming column, carried over from the 1-D sweep's names at (ref1, nominal param2)
    col_letters, letter_of_flat = None, {}
    if col_ok.any():
        ref2 = ref2 if col_ok[ref2] else int(np.nonzero(col_ok)[0][0])
        at_ref = sorted((br for br in data.branches if br.at(ref1) is not None), key=lambda b: b.jump[b.at(ref1)])
        if len(at_ref) == int(col.counts[ref2]) and float(v2[ref2]) == float(p[param2]):
            col_letters = [br.letter for br in at_ref]
        for br in track_branches(col, ref=ref2, letters=col_letters, valid=col_ok):
            letter_of_flat.update({int(jj): br.letter for jj in br.jump})
    col_start = np.searchsorted(col.index, np.arange(n2 + 1))

    counts = np.full((n2, n1), -1, dtype=int)
    theta = np.full((n2, n1), np.nan)
    letters: set = set()
    for i2 in range(n2):
        jr, ok = row_jumps(i2)
        counts[i2] = np.where(ok, jr.counts, -1)
        if not ok[ref1] or not col_ok[i2]:
            continue
        nr = int(jr.counts[ref1])
        names = [letter_of_flat.get(int(col_start[i2]) + m) for m in range(nr)]
        if nr != int(col.counts[i2]) or any(n is None for n in names) or len(set(names)) != nr:
            names = None
        rb = track_branches(jr, ref=ref1, letters=names, valid=ok)
        for br in rb:
            letters.add(br.letter)
            if br.letter == letter:
                theta[i2, br.k] = br.theta
        if progress is not None and runner is None:
            progress(i2 + 1, n2)
    if letter not in letters:
        raise UsageError(f"--branch {letter}: no branch {letter!r} in the 2-D map",
                         "choose one of: " + ", ".join(sorted(letters)))
    return Map2D(param2, _spec(param2).unit, v2, counts, theta, letter, sorted(letters), errors)


# ============================================================================ tables
def column_names(param: str, unit: str) -> dict:
    """The CSV/table column labels (units in brackets) for a sweep of ``param``."""
    per = f"deg/{unit}" if unit and unit != "-" else "deg"
    return {
        "value": f"{param} [{unit or '-'}]",
        "branch": "branch",
        "direction": "direction",
        "theta": "theta [deg]",
        "ad": f"dtheta_dk AD [{per}]",
        "fd": f"dtheta_dk FD [{per}]",
        "h": f"FD step [{unit or '-'}]",
        "rel": "rel diff [-]",
        "F_n": "F_n at root [N]",
        "count": "jumps per revolution [-]",
        "reversal": "rod-load reversal [deg]",
        "reverse_pct": "peak reverse load [%]",
        "status": "status",
        "error": "error",
    }


def sensitivity_table(data: SensitivityData):
    """One row per sweep point and branch (``sensitivity.csv``); SI units, angles in degrees.

    A sweep point without jumps gives one row with ``status`` = ``no jumps``; a failed point one
    row with ``status`` = ``failed`` and its error message; a jump whose FD could not be formed
    has ``status`` = ``fd failed``; a jump flagged near a switch (point models that flag them, the
    DAE) ``near switch``, with the reason in ``error``.
    """
    import pandas as pd

    c = column_names(data.param, data.unit)
    j = data.jumps
    letter = np.full(j.theta.size, "", dtype=object)
    for br in data.branches:
        letter[br.jump] = br.letter
    rows = []
    starts = np.searchsorted(j.index, np.arange(data.values.size + 1))
    for k, v in enumerate(data.values):
        rl_rev = data.rod_load["reversal_deg"][k]
        rl_pct = data.rod_load["peak_reverse_percent"][k]
        common = {c["value"]: float(v), c["count"]: int(data.counts[k]) if data.ok[k] else None,
                  c["reversal"]: float(rl_rev), c["reverse_pct"]: float(rl_pct)}
        blank = {c[x]: None for x in ("branch", "direction", "theta", "ad", "fd", "h", "rel", "F_n")}
        if not data.ok[k]:
            rows.append({**common, **blank, c["status"]: "failed", c["error"]: data.errors[k] or ""})
            continue
        if starts[k] == starts[k + 1]:
            rows.append({**common, **blank, c["status"]: "no jumps", c["error"]: ""})
            continue
        for i in range(starts[k], starts[k + 1]):
            fd_ok = bool(np.isfinite(data.fd[i]))
            near = bool(data.near_switch[i])
            status = "near switch" if near else "ok" if fd_ok else "fd failed"
            error = data.switch_reason[i] if near else "" if fd_ok else \
                "no sign change of F_n around the predicted root at k ± h"
            rows.append({**common, c["branch"]: letter[i], c["direction"]: "up" if j.direction[i] > 0 else "down",
                         c["theta"]: math.degrees(j.theta[i]), c["ad"]: math.degrees(j.dtheta_dk[i]),
                         c["fd"]: math.degrees(data.fd[i]), c["h"]: float(data.fd_step[i]),
                         c["rel"]: float(data.rel[i]), c["F_n"]: float(j.F_n[i]),
                         c["status"]: status, c["error"]: error})
    order = [c[x] for x in ("value", "branch", "direction", "theta", "ad", "fd", "h", "rel", "F_n", "count",
                            "reversal", "reverse_pct", "status", "error")]
    return pd.DataFrame(rows, columns=order)


def map2d_table(data: SensitivityData):
    """One row per point of the 2-D map (``map2d.csv``)."""
    import pandas as pd

    m = data.map2d
    rows = []
    err = {(i2, i1): e for i2, i1, e in m.errors}
    for i2, w in enumerate(m.values2):
        for i1, v in enumerate(data.values):
            e = err.get((i2, i1))
            rows.append({f"{data.param} [{data.unit or '-'}]": float(v), f"{m.param2} [{m.unit2 or '-'}]": float(w),
                         "jumps per revolution [-]": int(m.counts[i2, i1]) if m.counts[i2, i1] >= 0 else None,
                         f"theta {m.letter} [deg]": math.degrees(m.theta[i2, i1]),
                         "status": "failed" if e else "ok", "error": e or ""})
    return pd.DataFrame(rows)


def rod_load_rows(data: SensitivityData) -> list[dict]:
    """One row per sweep point of the rod-load reversal table."""
    rl = data.rod_load
    u = data.unit or "-"
    return [{f"{data.param} [{u}]": float(v), "compression [deg]": float(rl["compression_deg"][k]),
             "tension [deg]": float(rl["tension_deg"][k]), "reversal [deg]": float(rl["reversal_deg"][k]),
             "peak compression [N]": float(rl["peak_compression_N"][k]),
             "peak tension [N]": float(rl["peak_tension_N"][k]),
             "peak reverse load [%]": float(rl["peak_reverse_percent"][k]),
             "meets API 618": ("–" if not np.isfinite(rl["meets_api618"][k]) else
                               "yes" if rl["meets_api618"][k] else "no")}
            for k, v in enumerate(data.values)]


def branch_summary(data: SensitivityData) -> list[dict]:
    """Per branch: letter, direction, first/last sweep value, points, angle at both ends [deg]."""
    out = []
    for br in data.branches:
        a = data.branch_arrays(br)
        r = a["rel"][np.isfinite(a["rel"]) & ~data.near_switch[br.jump]]
        out.append({"branch": br.letter, "direction": "up" if br.direction > 0 else "down",
                    "from": float(data.values[br.first]), "to": float(data.values[br.last]),
                    "n_points": int(br.k.size),
                    "theta_first_deg": float(np.degrees(br.theta[0])),
                    "theta_last_deg": float(np.degrees(br.theta[-1])),
                    "max_rel_diff_ad_fd": float(r.max()) if r.size else None})
    return out


# ============================================================================ report
@dataclass
class SensitivityReport:
    """The rendered sensitivity report, held in memory until :meth:`write`.

    Attributes
    ----------
    page
        The :class:`~xh_dae.reports.html.HtmlReport`.
    images
        File name -> PNG bytes (the same images as embedded in the page).
    tables
        File name -> pandas DataFrame (``sensitivity.csv``, ``map2d.csv``).
    summary
        Every number the page states (``summary.json``).
    params_toml
        The resolved parameter set (``params.toml``).
    footer
        Last line of the page.
    """

    page: object
    images: dict
    tables: dict
    summary: dict
    params_toml: str
    footer: str

    def write(self, out_dir) -> dict:
        """Write PNGs, CSVs, ``params.toml``, ``summary.json`` and, last, ``index.html`` (all atomic)."""
        from pathlib import Path

        from ..io import atomic_path, write_csv, write_json, write_text

        out = Path(out_dir)
        for name, png in self.images.items():
            with atomic_path(out / name) as tmp:
                tmp.write_bytes(png)
        for name, df in self.tables.items():
            write_csv(out / name, df, float_format="%.17g")
        write_text(out / "params.toml", self.params_toml)
        summary = {**self.summary, "output_dir": str(out)}
        write_json(out / "summary.json", summary)
        self.page.write(out / "index.html", footer=self.footer)
        log.debug("wrote the sensitivity report to %s", out)
        return summary


def _param_rows(params, swept: dict) -> list[dict]:
    from ..parameters import SPECS

    rows = []
    for name, s in SPECS.items():
        v = params[name]
        if isinstance(v, bool):
            v = "true" if v else "false"
        rows.append({"name": name, "value": v, "unit": s.unit or "–",
                     "swept": swept.get(name, ""), "description": s.description})
    return rows


def _mark_near_switch(fig, data: SensitivityData) -> None:
    """Grey crosses on the relative-difference panel at the jumps flagged near a switch."""
    from ..plotting import sensitivity as ps

    scale, _ = ps.display_unit(data.unit)
    bx = fig.axes[1]
    sel = np.nonzero(data.near_switch & np.isfinite(data.rel))[0]
    if sel.size:
        bx.semilogy(data.values[data.jumps.index[sel]] * scale, np.maximum(data.rel[sel], 1e-17), "x", color="0.4",
                    ms=6, mew=1.2, label="near switch (excluded)")
        bx.legend(fontsize=7.5, loc="best", ncol=3)


def _dae_texts(data: SensitivityData) -> dict:
    """The DAE model's sentences for the report (method, FD step, switches) and its summary block."""
    from . import sensitivity_dae as sd

    o = {"guide": sd.DEFAULT_GUIDE, "rod_modes": sd.DEFAULT_ROD_MODES, "cycles": sd.DEFAULT_CYCLES,
         "points_per_rev": sd.DEFAULT_POINTS_PER_REV, "rtol": sd.DEFAULT_RTOL, "atol": sd.DEFAULT_ATOL,
         **data.model_options}
    guide = o["guide"]
    what = ("the sign changes of the guide multiplier F_n (bilateral guide, y3 = −d held: the paper's model)"
            if guide == "bilateral" else
            "the lift-offs of the guide-to-guide jumps (contact guide with clearance: the crank angle where the "
            "penetration of the guide being left falls through zero)")
    info = [i for i in data.point_info if i]
    n_comp = sum(int(i.get("libraries_compiled", 0)) for i in info)
    compiled = all(i.get("compiled") for i in info) if info else None
    eta, eta_min = sd.FD_ETA[guide]
    fd = (f"FD step h = clip({eta:g} · min(|δ|, S), {eta_min:g} S, {eta:g} S) per sweep point, δ the distance to the "
          "nearest fold from the normal form of the event signal at each root, δ ≈ H_t²/(2 H_tt H_k), S the sweep "
          "scale; two plain runs at k ± h on the nominal run's output times and from its initial guess")
    notes = [
        f"DAE: guide {guide}, {o['rod_modes']} Rayleigh–Ritz rod functions, {o['cycles']} revolutions from the "
        f"quasi-static start (the last one analysed), {o['points_per_rev']} output points per revolution, IDAS rtol "
        f"{o['rtol']:g}, atol {o['atol']:g}" + ("" if compiled is None else
                                                 f", {'compiled' if compiled else 'interpreted'} code")
        + f"; {n_comp} libraries compiled during the sweep (the others loaded from the disk cache).",
        "Jump angles: " + what + "; located on the cubic Hermite interpolant of the event signal and its exact "
        "time derivative between output points.",
        sd.METHOD_TEXT + ".",
        sd.SWITCH_TEXT,
        "Relative difference |AD − FD| / max(|AD|, |FD|, r/target), r = ε/(2h) the resolution of the FD with the "
        f"angle noise ε = {sd.ANGLE_NOISE_RAD:g} rad of a run (measured): a smaller derivative cannot be "
        "checked to the target by this FD (e.g. of a jump that does not depend on k, where both derivatives are "
        "noise).",
    ]
    if data.param == "speed_rpm":
        notes.append(sd.OMEGA_TEXT)
    return {
        "intro": f"How the jump angles θ_j — here {what} — move when {data.param} changes, computed with the DAE "
                 "model (CasADi/IDAS, Rayleigh–Ritz rod). Each jump is followed along the sweep as a branch; "
                 + sd.METHOD_TEXT + "; checked against central finite differences of two more simulations per "
                 "point. Where the number of jumps per revolution changes, branches are born or die, located by "
                 "multisection on the jump count of DAE runs.",
        "roots": f"{'sign changes of F_n' if guide == 'bilateral' else 'lift-offs'} of the DAE's last revolution, "
                 f"Hermite interpolation between {o['points_per_rev']} output points per revolution",
        "fd": fd,
        "fd_rule": f"h = clip({eta:g}*min(|delta|, S), {eta_min:g}*S, {eta:g}*S), delta = H_t^2/(2 H_tt H_k) "
                   f"(guide {guide})",
        "ad_fd": "The central difference (θ(k + h) − θ(k − h))/2h differences the same Hermite-interpolated angle "
                 "the AD differentiates, from two runs without sensitivities at k ± h on the nominal run's output "
                 "times and from its initial guess. Its truncation error grows like (h/δ)²/8 as a fold at distance "
                 "δ is approached, its noise like ε/(h |dθ/dk|) with ε the integration error of an angle; " + fd
                 + ". " + sd.SWITCH_TEXT,
        "notes": notes,
        "summary": {"options": o, "points_with_info": len(info), "libraries_compiled_during_sweep": n_comp,
                    "all_compiled": compiled, "idas_steps_total": int(sum(i.get("idas_steps", 0) for i in info)),
                    "near_switch_jumps": int(data.near_switch.sum()),
                    "angle_noise_rad": sd.ANGLE_NOISE_RAD},
    }


def build_sensitivity_report(data: SensitivityData, dpi: float = 110, command: str | None = None
                             ) -> SensitivityReport:
    """Draw the figures and assemble page, tables and summary in memory (nothing is written)."""
    from .. import __version__
    from ..parameters import to_toml
    from ..plotting import sensitivity as ps
    from .html import HtmlReport

    p, param, unit = data.params, data.param, data.unit
    command = command or f"xh-report sensitivity --param {param}"
    scale, dunit = ps.display_unit(unit)
    disp = (lambda v: f"{v * scale:.6g} {dunit}") if dunit and dunit != "-" else (lambda v: f"{v:.6g}")
    vals = data.values
    c = column_names(param, unit)
    mx = data.max_rel_diff()
    quasi = data.model == "quasi-static"
    target = data.target
    dae = _dae_texts(data) if not quasi else None

    rep = HtmlReport(f"Sensitivity of the jump angles to {param}",
                     subtitle=f"xh-dae {__version__} · {data.model} model · parameter set \"{p.name}\" · "
                              f"{param} from {disp(vals[0])} to {disp(vals[-1])} ({vals.size} points, {data.how})",
                     dpi=dpi)
    if quasi:
        rep.paragraph(
            f"How the jump angles θ_j — the crank angles where the guide normal force F_n changes sign and the "
            f"crosshead is pushed from one guide to the other — move when {param} changes, computed with the "
            f"{data.model} model. Each jump is followed along the sweep as a branch; dθ_j/dk is computed by automatic "
            "differentiation (implicit-function theorem on F_n(θ, k) = 0, dθ/dk = −(∂F_n/∂k)/(∂F_n/∂θ), partial "
            "derivatives by CasADi) and checked against central finite differences; where the number of jumps per "
            "revolution changes, two jumps are born or die together, located by bisection (multisection) on the root "
            "count and Newton's method on the fold condition F_n = ∂F_n/∂θ = 0.")
    else:
        rep.paragraph(dae["intro"])

    # -------------------------------------------------------------- summary
    rep.heading("Summary", id="summary")
    ev_txt = [f"{e.kind} of branches {'/'.join(e.branches) or '?'} at {param} = {e.value:.12g} {unit} "
              f"({disp(e.value)}), crank angle {math.degrees(e.theta):.4f}°: {e.count_below} → {e.count_above} "
              f"jumps per revolution" for e in data.events]
    n_fail = int((~data.ok).sum())
    counts_ok = data.counts[data.ok]
    bullets = [
        f"{len(data.branches)} branches ({', '.join(b.letter for b in data.branches)}); "
        f"{int(counts_ok.min()) if counts_ok.size else 0}–{int(counts_ok.max()) if counts_ok.size else 0} "
        "jumps per revolution over the sweep.",
        *(ev_txt or ["No birth or death of branches inside the sweep."]),
        (f"AD vs central FD: largest relative difference {mx['max']:.2e} (branch {mx['branch']} at {param} = "
         f"{disp(mx['value'])}) over {mx['n_compared']} jumps; target ≤ {target:g} — "
         f"{'met' if mx['max'] <= target else 'NOT met'}." if mx["n_compared"] else
         "No FD comparison available.")
        + (f" {mx['n_near_switch']} jumps near a switch are excluded (status 'near switch' in sensitivity.csv; "
           f"largest relative difference including them {mx['max_incl_near_switch']:.2e})."
           if data.flags_switches and mx.get("n_near_switch") else ""),
        (f"API 618 rod-load reversal: {np.nanmin(data.rod_load['reversal_deg']):.1f}°–"
         f"{np.nanmax(data.rod_load['reversal_deg']):.1f}° of reversal, peak reverse load "
         f"{np.nanmin(data.rod_load['peak_reverse_percent']):.1f}–{np.nanmax(data.rod_load['peak_reverse_percent']):.1f} %"
         f" of the peak load (minimums {API618_MIN_REVERSAL_DEG:g}° and {API618_MIN_REVERSE_PEAK_PERCENT:g} %)."),
        f"Sweep computed {data.runner.get('mode', data.how)}"
        + (f" with {data.runner['workers']} workers" if data.how == "per point" else "")
        + (f"; {n_fail} of {vals.size} points failed (status 'failed' in sensitivity.csv)." if n_fail
           else "; no point failed."),
    ]
    rep.bullets(bullets)
    if data.notes or data.range_text or dae:
        rep.bullets(([f"Range: {data.range_text}."] if data.range_text else []) + data.notes
                    + (dae["notes"] if dae else []), cls="note")

    # -------------------------------------------------------------- branches and events
    rep.heading("Branches, births and deaths", id="branches-section")
    brs = branch_summary(data)
    rep.table([{"branch": b["branch"], "direction": b["direction"], f"from [{unit}]": b["from"],
                f"to [{unit}]": b["to"], "points": b["n_points"], "θ first [deg]": b["theta_first_deg"],
                "θ last [deg]": b["theta_last_deg"], "max rel diff AD/FD [-]": b["max_rel_diff_ad_fd"]}
               for b in brs], id="branches", caption="Branches over the sweep (θ unwrapped along each branch)",
              formats={f"from [{unit}]": "{:.6g}", f"to [{unit}]": "{:.6g}", "θ first [deg]": "{:.4f}",
                       "θ last [deg]": "{:.4f}", "max rel diff AD/FD [-]": "{:.2e}"})
    ev_rows = [{"event": e.kind, "branches": "/".join(e.branches) or "?", f"{param} [{unit}]": e.value,
                f"{param} [{dunit}]": e.value * scale, "angle [deg]": math.degrees(e.theta),
                "jumps below": e.count_below, "jumps above": e.count_above,
                "bracket rel width [-]": e.rel_width, "method": e.method, "fold residual [-]": e.fold_residual}
               for e in data.events]
    if ev_rows:
        rep.table(ev_rows, id="events",
                  caption=(f"Where branches are born or die: {param} located by multisection on the root count to "
                           f"{EVENT_RTOL:g} relative, then Newton on F_n = ∂F_n/∂θ = 0" if quasi else
                           f"Where branches are born or die: {param} located by multisection on the jump count of "
                           f"DAE runs to {EVENT_RTOL_INTEGRATED:g} relative (brackets within {EVENT_MERGE_RTOL:g} "
                           "merged: at a fold the count of an integration flickers with its error). The count is "
                           "that of the output grid's Hermite interpolant of the event signal, so the value carries "
                           "its interpolation error too: 8e-9 relative at 360 points per revolution, 6e-6 at 90, "
                           "measured against the quasi-static model (bilateral, static rod)"),
                  formats={f"{param} [{unit}]": "{:.15g}", f"{param} [{dunit}]": "{:.12g}",
                           "angle [deg]": "{:.6f}", "bracket rel width [-]": "{:.1e}", "fold residual [-]": "{:.1e}"})
    else:
        rep.paragraph("The number of jumps per revolution does not change over the sweep.")

    # -------------------------------------------------------------- figures
    rep.heading("Figures", id="figures")
    images, figures = {}, []

    def add(file, fig, caption):
        blk = rep.figure(fig, caption, id=file.removesuffix(".png"))
        images[file] = blk.png
        figures.append({"file": file, "caption": caption, "id": blk.id, "bytes": len(blk.png)})

    ev_short = "; ".join(f"{e.kind} of {'/'.join(e.branches)} at {disp(e.value)}" for e in data.events) or \
        "no births or deaths in the sweep"
    add("fig_branches.png",
        ps.plot_branches(vals, data.branches, data.events, data.counts, param, unit,
                         f"Jump angles vs {param}", valid=data.ok),
        f"Jump angles θ_j({param}) of every branch (top; "
        + (f"roots of F_n refined to {ROOT_XTOL:g} rad" if quasi else dae["roots"])
        + f") and the number of jumps per revolution (bottom). ✱ and dashed lines: {ev_short}.")
    add("fig_zoom_180.png",
        ps.plot_branches(vals, data.branches, data.events, data.counts, param, unit,
                         f"Jump angles vs {param}: zoom near 180°", window_deg=ZOOM_WINDOW_DEG, valid=data.ok),
        f"Zoom of the previous figure onto the branches near the crank-end dead centre "
        f"({ZOOM_WINDOW_DEG[0]:g}°–{ZOOM_WINDOW_DEG[1]:g}°, the paper's Fig 9 region).")
    per = [data.branch_arrays(br) for br in data.branches]
    fig_check = ps.plot_sensitivity_check(vals, data.branches, [a["ad"] for a in per], [a["fd"] for a in per],
                                          [a["rel"] for a in per], data.events, param, unit, target,
                                          f"dθ/d{param}: AD vs central finite differences")
    if data.near_switch.any():
        _mark_near_switch(fig_check, data)
    add("fig_sensitivity_ad_fd.png", fig_check,
        f"Top: dθ_j/d{param} by AD (implicit-function theorem, lines) and by central finite differences (circles, "
        f"every few points). Bottom: their relative difference |AD − FD| / max(|AD|, |FD|) against the target "
        + (f"{target:g}. FD step h = clip(1e-4 · min(|δ|, S), 1e-7 S, 1e-4 S), with δ the distance to the nearest "
           f"fold from the fold normal form δ ≈ F_θ²/(2 F_θθ F_k) and S = {sweep_scale(vals):.6g} {unit} the sweep "
           "scale; dθ/dk grows without bound at a fold." if quasi else
           f"{target:g} ({dae['fd']}; S = {sweep_scale(vals):.6g} {unit}). Grey crosses: jumps near a switch, "
           "excluded from the target."))
    add("fig_rod_load.png",
        ps.plot_rod_load(vals, data.rod_load["reversal_deg"], data.rod_load["peak_reverse_percent"], param, unit,
                         f"API 618 rod-load reversal vs {param}", data.events),
        "API 618 rod-load reversal of the combined gas + inertia load at the crosshead pin along the sweep"
        + ("" if quasi else " (the DAE's conrod force F_x on the output grid, crossings on the local cubic)")
        + ": degrees of crank angle of the shorter load direction (top) and the peak reverse load as % of the peak "
        f"load (bottom), with the API 618 minimums ({API618_MIN_REVERSAL_DEG:g}°, "
        f"{API618_MIN_REVERSE_PEAK_PERCENT:g} %).")
    m = data.map2d
    if m is not None:
        add("fig_map_jumps.png",
            ps.plot_map_counts(vals, m.values2, np.where(m.counts >= 0, m.counts, np.nan), param, unit, m.param2,
                               m.unit2, f"Jumps per revolution over ({param}, {m.param2})"),
            f"Number of jumps per revolution over the 2-D sweep of {param} ({vals.size} values) and {m.param2} "
            f"({m.values2.size} values).")
        add(f"fig_map_branch_{m.letter}.png",
            ps.plot_map_angle(vals, m.values2, m.theta, m.letter, param, unit, m.param2, m.unit2,
                              f"Jump angle {m.letter} over ({param}, {m.param2})"),
            f"Angle of jump {m.letter} over the 2-D sweep (grey where branch {m.letter} does not exist). Names are "
            f"carried from the 1-D sweep along {m.param2}, then along each row of {param}.")

    # -------------------------------------------------------------- numbers
    rep.heading("AD vs finite differences", id="ad-fd")
    if quasi:
        rep.paragraph(
            f"For each jump the central difference (θ(k + h) − θ(k − h))/2h uses roots refined to {ROOT_XTOL:g} rad "
            "(the round-off floor of F_n) in brackets around θ ± h dθ/dk. Its truncation error grows like (h/δ)² as a "
            "fold at distance δ is approached, its round-off like 1e-14 rad/(h |dθ/dk|); hence the step "
            "h = clip(1e-4 · min(|δ|, S), 1e-7 S, 1e-4 S) with δ from the fold normal form and S the sweep scale "
            f"({sweep_scale(vals):.6g} {unit}).")
    else:
        rep.paragraph(dae["ad_fd"] + f" S = {sweep_scale(vals):.6g} {unit}.")
    rows = sensitivity_table(data)
    fmt = {c["value"]: "{:.10g}", c["theta"]: "{:.8f}", c["ad"]: "{:.10g}", c["fd"]: "{:.10g}", c["h"]: "{:.3g}",
           c["rel"]: "{:.2e}", c["F_n"]: "{:.2e}", c["reversal"]: "{:.3f}", c["reverse_pct"]: "{:.3f}"}
    rep.table(rows.drop(columns=[c["reversal"], c["reverse_pct"]]), id="numbers", formats=fmt,
              caption="Every sweep point and branch (the content of sensitivity.csv; SI units, angles in degrees)")
    rep.heading("Rod-load reversal", id="rod-load-section")
    rep.table(rod_load_rows(data), id="rod-load", caption="API 618 rod-load reversal at every sweep point",
              formats={f"{param} [{unit or '-'}]": "{:.10g}", "compression [deg]": "{:.3f}", "tension [deg]": "{:.3f}",
                       "reversal [deg]": "{:.3f}", "peak compression [N]": "{:.1f}", "peak tension [N]": "{:.1f}",
                       "peak reverse load [%]": "{:.3f}"})
    tables = {"sensitivity.csv": rows}
    table_ids = ["branches"] + (["events"] if ev_rows else []) + ["numbers", "rod-load"]
    if m is not None:
        rep.heading("2-D map", id="map2d-section")
        mrows = []
        for i2, w in enumerate(m.values2):
            cr = m.counts[i2][m.counts[i2] >= 0]
            tr = np.degrees(m.theta[i2][np.isfinite(m.theta[i2])])
            mrows.append({f"{m.param2} [{m.unit2 or '-'}]": float(w),
                          "jumps min": int(cr.min()) if cr.size else None,
                          "jumps max": int(cr.max()) if cr.size else None,
                          f"θ {m.letter} min [deg]": float(tr.min()) if tr.size else None,
                          f"θ {m.letter} max [deg]": float(tr.max()) if tr.size else None,
                          f"points with {m.letter}": int(tr.size)})
        rep.table(mrows, id="map2d",
                  caption=f"2-D map per value of {m.param2} (every grid point is in map2d.csv)",
                  formats={f"{m.param2} [{m.unit2 or '-'}]": "{:.6g}", f"θ {m.letter} min [deg]": "{:.4f}",
                           f"θ {m.letter} max [deg]": "{:.4f}"})
        tables["map2d.csv"] = map2d_table(data)
        table_ids.append("map2d")

    rep.heading("Parameters", id="parameters-section")
    swept = {param: f"{vals[0]:.6g} … {vals[-1]:.6g} ({vals.size})"}
    if m is not None:
        swept[m.param2] = f"{m.values2[0]:.6g} … {m.values2[-1]:.6g} ({m.values2.size})"
    rep.table(_param_rows(p, swept), header=["name", "value", "unit", "swept", "description"], id="parameters",
              caption=f"Parameter set \"{p.name}\" (SI units); the swept parameters take the values shown")
    table_ids.append("parameters")
    rep.heading("Files and reproduction", id="reproduce")
    links = " · ".join(f'<a href="{f}">{f}</a>' for f in [*tables, "summary.json", "params.toml"])
    rep.raw(f"<p>Data next to this page: {links}.</p>")
    rep.paragraph(f"Command: {command}. Use --params params.toml to rerun with the same parameter set.")

    summary = {
        "report": "sensitivity",
        "model": data.model,
        "how": data.how,
        "runner": data.runner,
        "parameter_set": p.name,
        "parameters": p.to_dict(),
        "param": param,
        "unit": unit,
        "range": {"lo": float(vals[0]), "hi": float(vals[-1]), "n": int(vals.size), "text": data.range_text},
        "naming_value": float(vals[data.ref]),
        "branches": brs,
        "events": [e.to_dict() for e in data.events],
        "ad_vs_fd": {**mx, "target": target, "met": bool(mx["n_compared"] and mx["max"] <= target),
                     "fd_step_rule": "h = clip(1e-4*min(|delta|, S), 1e-7*S, 1e-4*S), delta = F_t^2/(2 F_tt F_k)"
                     if quasi else dae["fd_rule"],
                     "sweep_scale": sweep_scale(vals), "root_xtol_rad": ROOT_XTOL if quasi else None},
        "rod_load": {"reversal_deg_min": float(np.nanmin(data.rod_load["reversal_deg"])),
                     "reversal_deg_max": float(np.nanmax(data.rod_load["reversal_deg"])),
                     "peak_reverse_percent_min": float(np.nanmin(data.rod_load["peak_reverse_percent"])),
                     "peak_reverse_percent_max": float(np.nanmax(data.rod_load["peak_reverse_percent"])),
                     "meets_api618_everywhere": bool(np.all(data.rod_load["meets_api618"][data.ok] == 1))},
        "points": {"n": int(vals.size), "failed": n_fail,
                   "errors": [{"value": float(vals[k]), "error": e} for k, e in enumerate(data.errors) if e]},
        "map2d": None if m is None else {"param2": m.param2, "unit2": m.unit2, "lo": float(m.values2[0]),
                                         "hi": float(m.values2[-1]), "n": int(m.values2.size), "branch": m.letter,
                                         "branches": m.letters, "failed": len(m.errors)},
        "notes": data.notes + (dae["notes"] if dae else []),
        **({"dae": dae["summary"]} if dae else {}),
        "figures": figures,
        "tables": table_ids,
        "files": [*images, *tables, "summary.json", "params.toml", "index.html"],
        "timings_s": data.timings,
        "index": "index.html",
        "dpi": dpi,
        "xh_dae_version": __version__,
        "command": command,
    }
    return SensitivityReport(rep, images, tables, summary, to_toml(p), f"xh-dae {__version__} · {command}")
