"""The numbers of a sensitivity sweep: :class:`SensitivityData` (and its 2-D map, :class:`Map2D`).

What :mod:`xh_dae.reports.sensitivity` renders: the jumps over the sweep with their AD and FD
derivatives, the branches and their births and deaths, the rod-load reversal, and per point its
status. Derived numbers — the largest AD-vs-FD difference, per-branch summaries, the rod-load range,
the DAE's solver statistics — are methods here, so that a page or a script reads the same numbers.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from ..branches import Branch
from ..jumps import JumpAngles
from .dae_point import ANGLE_NOISE_RAD, dae_options, fd_step_rule
from .fd import FD_STEP_RULE, ROOT_XTOL
from .ranges import sweep_scale
from .registry import ad_fd_target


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

    def to_summary(self) -> dict:
        """The map's extent and what it shows (``summary.json``)."""
        return {"param2": self.param2, "unit2": self.unit2, "lo": float(self.values2[0]),
                "hi": float(self.values2[-1]), "n": int(self.values2.size), "branch": self.letter,
                "branches": self.letters, "failed": len(self.errors)}

    def row_summary(self) -> list[dict]:
        """Per value of param2: ``value2``, the fewest and most jumps per revolution along the row,
        the smallest and largest angle of branch :attr:`letter` [rad] and the number of points where it
        exists (``None`` where nothing was computed)."""
        rows = []
        for i2, w in enumerate(self.values2):
            cr = self.counts[i2][self.counts[i2] >= 0]
            tr = self.theta[i2][np.isfinite(self.theta[i2])]
            rows.append({"value2": float(w), "jumps_min": int(cr.min()) if cr.size else None,
                         "jumps_max": int(cr.max()) if cr.size else None,
                         "theta_min": float(tr.min()) if tr.size else None,
                         "theta_max": float(tr.max()) if tr.size else None, "n_points": int(tr.size)})
        return rows


@dataclass(kw_only=True)
class SensitivityData:
    """The numbers of a sensitivity sweep (SI units, angles in rad): what the report renders.

    Built with keyword fields only (by :func:`~xh_dae.analysis.sensitivity.sweep.compute_sensitivity`);
    :meth:`to_summary` is every number of ``summary.json``.

    Attributes
    ----------
    params
        The parameter set (followers of the swept parameters pinned, see
        :func:`~xh_dae.analysis.sensitivity.ranges.pin_ties`).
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
        Field -> array over the sweep points (:func:`~xh_dae.physics.rodload.rod_load_sweep`).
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
        return ad_fd_target(self.model)

    @property
    def counts(self) -> np.ndarray:
        """Jumps per revolution per sweep point (−1 where the point failed)."""
        return np.where(self.ok, self.jumps.counts, -1)

    @property
    def scale(self) -> float:
        """The sweep scale S of the FD steps (:func:`~xh_dae.analysis.sensitivity.ranges.sweep_scale`)."""
        return sweep_scale(self.values)

    def count_range(self) -> tuple[int, int]:
        """The fewest and the most jumps per revolution over the valid points (0, 0 if none)."""
        c = self.counts[self.ok]
        return (int(c.min()), int(c.max())) if c.size else (0, 0)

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

    def branch_summary(self) -> list[dict]:
        """Per branch: letter, direction, first/last sweep value, points, angle at both ends [deg], and the
        largest AD-vs-FD relative difference away from switches."""
        out = []
        for br in self.branches:
            a = self.branch_arrays(br)
            r = a["rel"][np.isfinite(a["rel"]) & ~self.near_switch[br.jump]]
            out.append({"branch": br.letter, "direction": "up" if br.direction > 0 else "down",
                        "from": float(self.values[br.first]), "to": float(self.values[br.last]),
                        "n_points": int(br.k.size),
                        "theta_first_deg": float(np.degrees(br.theta[0])),
                        "theta_last_deg": float(np.degrees(br.theta[-1])),
                        "max_rel_diff_ad_fd": float(r.max()) if r.size else None})
        return out

    def rod_load_summary(self) -> dict:
        """Range of the API 618 rod-load reversal over the sweep, and whether every valid point meets it."""
        rl = self.rod_load
        return {"reversal_deg_min": float(np.nanmin(rl["reversal_deg"])),
                "reversal_deg_max": float(np.nanmax(rl["reversal_deg"])),
                "peak_reverse_percent_min": float(np.nanmin(rl["peak_reverse_percent"])),
                "peak_reverse_percent_max": float(np.nanmax(rl["peak_reverse_percent"])),
                "meets_api618_everywhere": bool(np.all(rl["meets_api618"][self.ok] == 1))}

    def dae_statistics(self) -> dict:
        """The DAE model's options (defaults filled in) and solver statistics summed over the points."""
        info = [i for i in self.point_info if i]
        return {"options": dae_options(**self.model_options), "points_with_info": len(info),
                "libraries_compiled_during_sweep": sum(int(i.get("libraries_compiled", 0)) for i in info),
                "all_compiled": all(i.get("compiled") for i in info) if info else None,
                "idas_steps_total": int(sum(i.get("idas_steps", 0) for i in info)),
                "near_switch_jumps": int(self.near_switch.sum()), "angle_noise_rad": ANGLE_NOISE_RAD}

    def to_summary(self) -> dict:
        """Every number of the sweep for ``summary.json`` (SI units; the report adds its files and figures)."""
        vals, quasi = self.values, self.model == "quasi-static"
        mx, target = self.max_rel_diff(), self.target
        guide = dae_options(**self.model_options)["guide"]
        return {
            "model": self.model,
            "how": self.how,
            "runner": self.runner,
            "parameter_set": self.params.name,
            "parameters": self.params.to_dict(),
            "param": self.param,
            "unit": self.unit,
            "range": {"lo": float(vals[0]), "hi": float(vals[-1]), "n": int(vals.size), "text": self.range_text},
            "naming_value": float(vals[self.ref]),
            "branches": self.branch_summary(),
            "events": [e.to_dict() for e in self.events],
            "ad_vs_fd": {**mx, "target": target, "met": bool(mx["n_compared"] and mx["max"] <= target),
                         "fd_step_rule": FD_STEP_RULE if quasi else fd_step_rule(guide),
                         "sweep_scale": self.scale, "root_xtol_rad": ROOT_XTOL if quasi else None},
            "rod_load": self.rod_load_summary(),
            "points": {"n": int(vals.size), "failed": int((~self.ok).sum()),
                       "errors": [{"value": float(vals[k]), "error": e} for k, e in enumerate(self.errors) if e]},
            "map2d": None if self.map2d is None else self.map2d.to_summary(),
            "notes": list(self.notes),
            **({} if quasi else {"dae": self.dae_statistics()}),
        }
