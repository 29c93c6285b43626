"""The dynamic (DAE) compressor model as one object: simulate cycles, tabulate, summarise.

:class:`DynamicModel` wraps the compressor DAE of :mod:`~xh_dae.models.compressor_dae`: it
starts on the quasi-static solution at θ = 0, integrates ``cycles`` revolutions with IDAS one
revolution at a time (progress reported per revolution), and keeps the last revolution — by
then the start-up transient of the rod and the contacts has decayed (the summary reports how
much the last revolution still differs from the one before). Outputs use the same column labels
as the quasi-static model (:mod:`xh_dae.columns`).
"""

from __future__ import annotations

import logging
import math
import time
from dataclasses import dataclass, field

import numpy as np
import pandas as pd

from .. import columns as C
from ..analysis.contact_events import contact_events, to_crank_angle_deg
from ..errors import UsageError
from ..numerics.crossings import sign_changes
from ..physics.kinematics import crank_speed
from ..solvers import MechanismSolution
from .compressor_dae import compressor_dae, parameter_values, quasi_static_start, structure_of
from .tolerances import absolute_tolerances

log = logging.getLogger(__name__)


@dataclass
class DynamicResult:
    """A simulated revolution of the dynamic model.

    Attributes
    ----------
    solution
        The builder's solution on the output grid of the last revolution.
    previous_end
        State (q, v) at the start of the reported revolution (periodicity check).
    parts
        Every revolution's solution when simulated with ``keep_all``.
    params, guide, rod_modes
        What was simulated.
    theta_start
        Crank angle [rad] at the start of the reported revolution (a multiple of 2π).
    stats
        Wall time, IDAS steps, compiled or not, drift.
    """

    solution: MechanismSolution
    params: object
    guide: str
    rod_modes: int
    theta_start: float
    cycles: int
    stats: dict = field(default_factory=dict)
    previous_end: dict = field(default_factory=dict)
    parts: list = field(default_factory=list)

    @property
    def omega(self) -> float:
        return crank_speed(self.params)

    def timeseries(self) -> pd.DataFrame:
        """The reported revolution, one row per output angle (labels of :mod:`xh_dae.columns`).

        ``time [s]`` counts from the start of the reported revolution; ``crank angle [deg]`` is
        in [0, 360].
        """
        s = self.solution
        t = s.t - s.t[0]
        theta = s.position("theta") - self.theta_start
        cols = {
            C.TIME: t,
            C.CRANK_ANGLE: np.degrees(theta),
            C.X3: s.position("x3"), C.V3: s.velocity("x3"), C.A3: s.acceleration("x3"),
            C.PHI: np.degrees(s.position("phi")),
            C.P: s["p_he"],
        }
        if "p_ce" in s.outputs:
            cols[C.P_CE] = s["p_ce"]
        cols.update({
            C.F_H: s["F_h"], C.ROD_LENGTH: s["L"], C.F_V: s["F_rod_tip"], C.F_R23: s["F_r23"],
            C.F_X: s["F_x"], C.F_N: s["F_n"],
            C.Y3: s.position("y3"), C.V_Y3: s.velocity("y3"), C.A_Y3: s.acceleration("y3"),
            C.F_LOWER: s["F_lower"], C.F_UPPER: s["F_upper"], C.F_ROD_TIP: s["F_rod_tip"],
        })
        for i in range(self.rod_modes):
            cols[C.modal(i + 1)] = s.position(f"q{i + 1}")
        cols[C.DRIVE_TORQUE] = s["drive_torque"]
        return pd.DataFrame(cols)

    def _angles(self, times) -> list[float]:
        return [float(a) for a in to_crank_angle_deg(np.asarray(times) - self.solution.t[0], self.omega)]

    def summary(self) -> dict:
        """Jump or lift-off/impact angles [deg], peak vertical acceleration, impacts, checks."""
        s = self.solution
        p = self.params
        out = {"model": "dae", "guide": self.guide, "rod_modes": self.rod_modes, "cycles": self.cycles}
        a_y = s.acceleration("y3")
        out["peak_vertical_acceleration_m_s2"] = float(np.max(np.abs(a_y)))
        if self.guide == "bilateral":
            tc, falling = sign_changes(s.t, s["F_n"])
            out["jump_angles_deg"] = self._angles(tc)
            out["jump_directions"] = ["up" if f else "down" for f in falling]
            out["jumps_per_revolution"] = len(tc)
        else:
            lower, upper = -p["subsidence"], -p["subsidence"] + p["guide_clearance"]
            # the revolution is (nearly) periodic: analyse it twice in a row so that a jump
            # whose lift-off is late in the revolution and whose impact is early is seen whole
            period = s.t[-1] - s.t[0]
            t2 = np.concatenate([s.t, s.t[1:] + period])
            y2 = np.concatenate([s.position("y3"), s.position("y3")[1:]])
            v2 = np.concatenate([s.velocity("y3"), s.velocity("y3")[1:]])
            ev = contact_events(t2, y2, v2, lower, upper)
            ev = ev.within(s.t[0], s.t[-1])
            out["liftoff_angles_deg"] = self._angles(ev.liftoff_times)
            out["liftoff_from"] = ev.liftoff_guides
            out["impact_angles_deg"] = self._angles(ev.landing_times)
            out["impact_on"] = ev.landing_guides
            out["all_impact_angles_deg"] = self._angles(ev.impact_times)
            out["impacts_per_revolution"] = int(ev.impact_times.size)
            out["jumps_per_revolution"] = int(ev.liftoff_times.size)
            y3 = s.position("y3")
            out["max_penetration_lower_m"] = float(max(0.0, np.max(lower - y3)))
            out["max_penetration_upper_m"] = float(max(0.0, np.max(y3 - upper)))
            out["peak_contact_force_N"] = float(max(np.max(s["F_lower"]), np.max(s["F_upper"])))
        out["peak_rod_tip_force_N"] = float(np.max(np.abs(s["F_rod_tip"])))
        if self.previous_end:
            names = s.coordinate_names
            dy = abs(self.previous_end["q"][names.index("y3")] - s.q[-1, names.index("y3")])
            dv = abs(self.previous_end["v"][names.index("y3")] - s.v[-1, names.index("y3")])
            out["periodicity_y3_m"] = float(dy)
            out["periodicity_v_y3_m_s"] = float(dv)
        out["constraint_drift_m"] = s.drift
        out["solver"] = self.stats
        return out


class DynamicModel:
    """The DAE compressor model (see :mod:`~xh_dae.models.compressor_dae`) for one parameter set.

    Parameters
    ----------
    params
        A :class:`~xh_dae.parameters.ParameterSet`.
    guide
        ``"contact"`` (lower and upper guide with clearance) or ``"bilateral"`` (y3 = −d held,
        the paper's model).
    rod_modes
        Number N of Rayleigh–Ritz functions of the piston rod (0: the paper's static rod law).
    rtol, atol
        IDAS tolerances. ``atol="scaled"`` (default) gives every state its own absolute
        tolerance ``rtol × characteristic scale`` (:mod:`~xh_dae.models.tolerances`); a number
        is one absolute tolerance for all.
    compiled
        ``"auto"``: compiled C code (cached on disk) when a C compiler exists.
    energy
        Add the energy-bookkeeping quadratures (drive and gas work, dissipation).
    """

    name = "dae"

    def __init__(self, params, guide: str = "contact", rod_modes: int = 4, rtol: float = 1e-8,
                 atol="scaled", compiled="auto", energy: bool = False):
        if not 1e-14 <= rtol <= 1e-2:
            raise UsageError(f"--rtol {rtol:g} is out of range", "use a value between 1e-12 and 1e-3 (default 1e-8)")
        self.params = params
        self.guide = guide
        self.rod_modes = int(rod_modes)
        self.structure = structure_of(params, guide, rod_modes, energy)
        self.rtol, self.compiled = float(rtol), compiled
        self.dae = compressor_dae(params, guide, rod_modes, energy)
        if isinstance(atol, str):
            if atol != "scaled":
                raise UsageError(f"unknown atol {atol!r}", "use 'scaled' or a number")
            self.atol = absolute_tolerances(params, self.dae, self.rtol)
            self.atol_label = "scaled"
        else:
            self.atol = self.atol_label = float(atol)

    @property
    def omega(self) -> float:
        return crank_speed(self.params)

    def crank_angle_deg(self, t: float) -> float:
        """Crank angle [deg] in [0, 360) at time ``t`` (for error messages)."""
        return math.degrees(math.fmod(self.omega * t, 2 * math.pi))

    def simulate(self, cycles: int = 3, points_per_rev: int = 3600, progress=None,
                 keep_all: bool = False, **idas_options) -> DynamicResult:
        """Integrate ``cycles`` revolutions from the quasi-static start; keep the last one.

        Parameters
        ----------
        cycles
            Revolutions to simulate (≥ 1); results are those of the last.
        points_per_rev
            Output points per revolution (the reported one also includes its end point).
        progress
            Callable ``progress(done, total)`` called after each revolution (e.g. a
            :class:`~xh_dae.progress.ProgressBar`).
        keep_all
            Keep every revolution on the output grid (energy checks, transients).
        **idas_options
            Further IDAS options.

        Raises
        ------
        SolverError
            With the time and crank angle where IDAS failed.
        """
        cycles, ppr = int(cycles), int(points_per_rev)
        if cycles < 1:
            raise UsageError(f"--cycles {cycles} must be at least 1", "use --cycles 3 (default)")
        if ppr < 8:
            raise UsageError(f"--points-per-rev {ppr} is too small", "use at least 8 (default 3600)")
        period = 2 * math.pi / self.omega
        pv = parameter_values(self.params)
        ini = quasi_static_start(self.params, self.structure)
        q, v, aux = ini.q, ini.v, None
        t0 = 0.0
        self.dae.oracle(self.compiled)  # compile or load outside the timed loop
        wall = time.perf_counter()
        steps, parts, start_of_last = 0, [], {}
        for k in range(cycles):
            full = k == cycles - 1 or keep_all
            grid = t0 + period * (np.arange(ppr + 1) / ppr if full else np.arange(1, 5) / 4)
            if k == cycles - 1:
                start_of_last = {"q": dict(q), "v": dict(v)}
            sol = self.dae.solve(grid, q, v, pv, t0=t0, aux0=aux, rtol=self.rtol, atol=self.atol,
                                 compiled=self.compiled, fixed=("theta",),
                                 crank_angle_deg=self.crank_angle_deg, **idas_options)
            steps += int(sol.stats.get("nsteps", 0))
            q = dict(zip(sol.coordinate_names, sol.q[-1]))
            v = dict(zip(sol.coordinate_names, sol.v[-1]))
            aux = dict(zip(sol.state_names, sol.aux[-1])) if sol.state_names else None
            t0 = float(sol.t[-1])
            if keep_all:
                parts.append(sol)
            if progress is not None:
                progress(k + 1, cycles)
        wall = time.perf_counter() - wall
        stats = {"wall_s": wall, "ms_per_rev": 1e3 * wall / cycles, "idas_steps": steps,
                 "compiled": bool(sol.stats.get("compiled")), "rtol": self.rtol, "atol": self.atol_label}
        prev = {}
        if cycles > 1:
            names = sol.coordinate_names
            prev = {"q": np.array([start_of_last["q"][n] for n in names]),
                    "v": np.array([start_of_last["v"][n] for n in names])}
        res = DynamicResult(sol, self.params, self.guide, self.rod_modes,
                            theta_start=2 * math.pi * (cycles - 1), cycles=cycles, stats=stats,
                            previous_end=prev, parts=parts)
        return res
