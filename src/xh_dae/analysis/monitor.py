"""The monitoring view of a record: everything on one crank-angle axis (the ``xh-report monitor`` data).

Steps, each a function of its own:

1. :func:`record_angles` — the crank angle of every sample (the record's crank-angle column, else
   ω (t − t_ref) + φ at the parameter set's speed) and its revolution: revolution *k* holds the
   samples with 2πk ≤ θ − θ_first < 2π(k + 1) (the dataset windows' rule, in angle); samples after the
   last complete revolution are left out.
2. :func:`revolution_mean` — every revolution interpolated (periodic, linear) onto one grid of
   crank angles and averaged.
3. :func:`measured_pressures` — cylinder-pressure columns of the record (``p_head [Pa]``,
   ``p_crank [bar]``, ...), if it has them.
4. :func:`compute_monitor` — the model on the same axis: cylinder pressure (measured if present,
   else the model's: polytropic cycle or pressure card), combined rod load F_x = m3 ẍ3 + F_h and
   its API 618 reversal (:mod:`~xh_dae.physics.rodload`, with the measured pressure as a card when
   there is one), quasi-static jump angles (:mod:`~xh_dae.analysis.jumps`), the DAE's lift-off and
   impact angles (:class:`~xh_dae.models.dynamic.DynamicModel`, contact guide, as ``xh-sim``), the
   impacts detected in the signal (:mod:`~xh_dae.analysis.impacts_detected`) and the segment table
   (:mod:`~xh_dae.analysis.segments`).
"""

from __future__ import annotations

import logging
import math
from dataclasses import dataclass, field

import numpy as np
import pandas as pd

from .. import columns as C
from ..errors import DataError, UsageError
from ..models.dynamic import DynamicModel
from ..physics.forces import quasi_static_forces
from ..physics.kinematics import crank_speed
from ..physics.pressure_card import CRANK, HEAD, UNITS, PressureCard
from ..physics.rodload import rod_load_reversal
from . import segments as S
from .impacts_detected import DetectedImpacts, detect_impacts, nearest_model_impacts
from .jumps import jump_angles

log = logging.getLogger(__name__)

TWO_PI = 2.0 * math.pi
#: revolutions the DAE integrates (the last is reported, as ``xh-sim``'s default)
DAE_CYCLES = 3
#: DAE output points per revolution (0.1°)
DAE_POINTS = 3600


@dataclass
class RecordAngles:
    """Crank angle and revolution of the samples kept (step 1 of the module doc).

    Attributes
    ----------
    theta
        Unwrapped crank angle of every sample [rad].
    revolution
        Revolution of every sample (``-1``: after the last complete revolution, left out).
    revolutions
        Number of complete revolutions.
    source
        How the angles were obtained, in words.
    """

    theta: np.ndarray
    revolution: np.ndarray
    revolutions: int
    source: str

    @property
    def kept(self) -> np.ndarray:
        """Mask of the samples in complete revolutions."""
        return self.revolution >= 0


def record_angles(dataset, omega: float, phase: float | None = None, t_ref: float | None = None) -> RecordAngles:
    """Crank angles and revolutions of a dataset's samples (module doc, step 1).

    Parameters
    ----------
    dataset
        A :class:`~xh_dae.estimation.dataset.Dataset`; its ``crank_angle`` (key-phasor, unwrapped
        [rad]) is used when present.
    omega
        Crank speed [rad/s] of the parameter set (for records without a crank-angle column).
    phase
        Crank angle at ``t_ref`` [rad] (default 0).
    t_ref
        Time of that crank angle [s] (default: the first sample).

    Raises
    ------
    DataError
        If the record holds less than one complete revolution.
    """
    t = dataset.time
    if dataset.crank_angle is not None:
        theta = np.asarray(dataset.crank_angle, dtype=float)
        source = "the record's crank-angle column"
    else:
        t_ref = float(t[0]) if t_ref is None else float(t_ref)
        ph = 0.0 if phase is None else float(phase)
        theta = omega * (t - t_ref) + ph
        source = (f"time × the parameter set's speed ({omega * 30 / math.pi:g} rpm), crank angle "
                  f"{math.degrees(ph) % 360:.3f}° at t = {t_ref:g} s")
    rel = (theta - theta[0]) / TWO_PI
    step = float(np.median(np.diff(rel))) if rel.size > 1 else 0.0
    total = int(math.floor(rel[-1] + step + 1e-6))
    if total < 1:
        raise DataError(f"{dataset.source}: the record covers {rel[-1] + step:.3g} revolutions, less than one",
                        "record at least one full revolution, or check speed_rpm (--set speed_rpm=...)")
    rev = np.floor(rel + 1e-9).astype(int)
    rev[rev >= total] = -1
    return RecordAngles(theta, rev, total, source)


def revolution_mean(angles: RecordAngles, a, grid_deg) -> tuple[np.ndarray, np.ndarray]:
    """Every complete revolution of ``a`` on ``grid_deg`` (periodic linear interpolation) and their mean.

    Returns
    -------
    per_rev, mean : ndarray
        Shape (revolutions, grid) and (grid,).
    """
    a = np.asarray(a, dtype=float)
    deg = np.mod(np.degrees(angles.theta), 360.0)
    rows = []
    for k in range(angles.revolutions):
        m = angles.revolution == k
        o = np.argsort(deg[m])
        rows.append(np.interp(grid_deg, deg[m][o], a[m][o], period=360.0))
    per = np.array(rows)
    return per, per.mean(axis=0)


def measured_pressures(path, n: int) -> dict[str, np.ndarray]:
    """Cylinder-pressure columns of a record file, in Pa: ``{"p_head": ..., "p_crank": ...}`` (those present).

    A column counts when its quantity name is ``p_head`` or ``p_crank`` and its unit is one of
    :data:`~xh_dae.physics.pressure_card.UNITS` (``p_head [bar]``); values are absolute.
    Records whose row count differs from ``n`` (resampled on loading) are not used (logged).

    Raises
    ------
    DataError
        A pressure column with an unknown unit or with non-numeric or non-finite values.
    """
    header = pd.read_csv(path, nrows=0, comment=None).columns
    found = {}
    for col in header:
        name = C.name_of(str(col)).strip()
        if name not in (HEAD, CRANK):
            continue
        unit = C.unit_of(str(col).strip())
        if unit not in UNITS:
            raise DataError(f"{path}: pressure column {col!r} has the unit {unit!r}",
                            "name it e.g. 'p_head [Pa]', 'p_head [bar]' or 'p_head [psi]' (absolute)")
        found[name] = (col, UNITS[unit])
    if not found:
        return {}
    df = pd.read_csv(path, usecols=[c for c, _ in found.values()])
    if len(df) != n:
        log.warning("%s: the pressure columns are not used: the record was resampled on loading", path)
        return {}
    out = {}
    for name, (col, factor) in found.items():
        v = pd.to_numeric(df[col], errors="coerce").to_numpy(dtype=float)
        bad = np.nonzero(~np.isfinite(v))[0]
        if bad.size:
            raise DataError(f"{path}: pressure column {col!r} has a missing or non-numeric value in data row "
                            f"{bad[0] + 1}", "give a number in every row, or remove the column")
        out[name] = v * factor
    return out


@dataclass
class ModelEvents:
    """Model angles [deg] on the record's crank-angle axis."""

    jump_angles_deg: list
    jump_directions: list
    liftoff_angles_deg: list
    impact_angles_deg: list
    all_impact_angles_deg: list
    impact_on: list
    dae_angle_deg: np.ndarray
    dae_channels: dict


@dataclass
class MonitorData:
    """Everything the monitor report shows (module doc).

    Attributes
    ----------
    source
        The record file.
    params
        The model's parameter set (the fit's when a fit is given).
    angles
        :class:`RecordAngles` of the samples.
    channels
        Channel label -> samples of the complete revolutions [m/s²].
    grid_deg
        Crank-angle grid of the means and model curves [deg].
    per_rev, mean
        Channel label -> (revolutions, grid) array and mean over revolutions.
    pressure, pressure_source
        ``{"p_head": ..., "p_crank": ...}`` on the grid [Pa], and ``"measured"`` or the model's.
    rod_load
        F_x on the grid [N].
    reversal
        :class:`~xh_dae.physics.rodload.RodLoadReversal`.
    events
        :class:`ModelEvents`.
    detected
        :class:`~xh_dae.analysis.impacts_detected.DetectedImpacts` of the impact channel.
    nearest_deg, difference_deg
        Per detected impact: the nearest model impact and detected − model [deg].
    segments
        The segment table (:func:`~xh_dae.analysis.segments.segment_table`, exceedances marked).
    limits
        Channel label -> 36 limits [m/s²] (empty without ``--segment-limits``).
    fit
        The :class:`~xh_dae.reports.fit_file.FitFile`, or None.
    dataset_info
        :meth:`~xh_dae.estimation.dataset.Dataset.describe` of the record.
    warnings
        What the reader should know before trusting the angles (loading warnings, an unknown phase).
    """

    source: str
    params: object
    angles: RecordAngles
    channels: dict
    grid_deg: np.ndarray
    per_rev: dict
    mean: dict
    pressure: dict
    pressure_source: str
    rod_load: np.ndarray
    reversal: object
    events: ModelEvents
    detected: DetectedImpacts
    nearest_deg: np.ndarray
    difference_deg: np.ndarray
    segments: pd.DataFrame
    limits: dict = field(default_factory=dict)
    fit: object = None
    dataset_info: dict = field(default_factory=dict)
    warnings: list = field(default_factory=list)


def model_events(params, rod_modes: int = 4, rtol: float = 1e-8) -> ModelEvents:
    """Quasi-static jump angles and the contact DAE's lift-offs and impacts of ``params``.

    The DAE runs :data:`DAE_CYCLES` revolutions from the quasi-static start and reports the last
    (:meth:`~xh_dae.models.dynamic.DynamicResult.summary`, as ``xh-sim --guide contact``).
    """
    ja = jump_angles(params, with_sensitivity=False)
    res = DynamicModel(params, "contact", rod_modes, rtol=rtol).simulate(DAE_CYCLES, DAE_POINTS)
    s = res.summary()
    ts = res.timeseries()
    return ModelEvents(
        jump_angles_deg=[float(x) for x in ja.angles_deg()],
        jump_directions=["up" if d > 0 else "down" for d in ja.directions()],
        liftoff_angles_deg=s["liftoff_angles_deg"], impact_angles_deg=s["impact_angles_deg"],
        all_impact_angles_deg=sorted(s["all_impact_angles_deg"]), impact_on=s["impact_on"],
        dae_angle_deg=ts[C.CRANK_ANGLE].to_numpy(), dae_channels={C.A_Y3: ts[C.A_Y3].to_numpy(),
                                                                   C.A3: ts[C.A3].to_numpy()})


def compute_monitor(dataset, params, *, fit=None, phase: float | None = None, limits=None,
                    impact_channel: str | None = None, threshold: float | None = None,
                    rod_modes: int | None = None, events: ModelEvents | None = None) -> MonitorData:
    """The monitoring view of ``dataset`` (module doc).

    Parameters
    ----------
    dataset
        The record (:func:`~xh_dae.estimation.dataset.load_dataset`).
    params
        The model's parameter set (the fit's, :attr:`FitFile.params`, when a fit is given).
    fit
        A :class:`~xh_dae.reports.fit_file.FitFile`: its phase places a record without crank-angle
        column, its simulation settings run the DAE.
    phase
        Crank angle at the first sample [rad] for a record without a crank-angle column
        (overrides the fit's phase; default: the fit's, else 0).
    limits
        Channel label -> 36 segment limits [m/s²] (:func:`~xh_dae.analysis.segments.read_segment_limits`).
    impact_channel
        Channel the impacts are detected in (default ``a_y3 [m/s^2]`` if present, else the first).
    threshold
        Envelope threshold [m/s²] of the detection (default: :mod:`~xh_dae.analysis.impacts_detected`).
    rod_modes
        Rod functions of the DAE (default: the fit's, else 4).
    events
        Precomputed :class:`ModelEvents` (tests); default :func:`model_events`.
    """
    omega = crank_speed(params)
    t_ref = None
    warnings = list(dataset.warnings)
    if phase is None and fit is not None and fit.phase is not None:
        phase, t_ref = fit.phase, fit.t_start
    if dataset.crank_angle is None and phase is None:
        msg = ("the record has no crank-angle column and neither --fit nor --phase was given: its first sample "
               "is taken as crank angle 0, so measured and model angles differ by the record's unknown phase")
        log.warning(msg)
        warnings.append(msg)
    ang = record_angles(dataset, omega, phase, t_ref)
    keep = ang.kept
    chans = {k: np.asarray(v)[keep] for k, v in dataset.channels.items()}
    if impact_channel is None:
        impact_channel = C.A_Y3 if C.A_Y3 in chans else next(iter(chans))
    elif impact_channel not in chans:
        raise UsageError(f"--impact-channel {impact_channel!r} is not a channel of the record",
                         "the record has " + ", ".join(map(repr, chans)))
    kept_angles = RecordAngles(ang.theta[keep], ang.revolution[keep], ang.revolutions, ang.source)
    per_rev_samples = keep.sum() / ang.revolutions
    grid = np.arange(int(round(per_rev_samples))) * 360.0 / round(per_rev_samples)
    per, mean = {}, {}
    for k, v in chans.items():
        per[k], mean[k] = revolution_mean(kept_angles, v, grid)
    # pressure and rod load on the grid: measured pressures become a card for the rod load
    theta_g = np.radians(grid)
    press = measured_pressures(dataset.source, dataset.n) if dataset.source != "<frame>" else {}
    p_rod = params
    if press:
        pm = {k: revolution_mean(kept_angles, v[keep], grid)[1] for k, v in press.items()}
        if bool(params["double_acting"]) and "p_crank" not in pm:
            raise DataError(f"{dataset.source}: the record has p_head but no p_crank column, which the "
                            "double-acting parameter set needs", "add the crank-end pressure column, or "
                            "--set double_acting=false")
        card = PressureCard.from_arrays(grid, pm["p_head"], pm.get("p_crank") if params["double_acting"] else None,
                                        "Pa", label=f"the pressure columns of {dataset.source}")
        p_rod = params.updated(pressure_card=card)
        pressure, p_source = pm, "measured (the record's pressure columns, mean over the revolutions)"
    else:
        qf = quasi_static_forces(theta_g, params)
        pressure = {"p_head": np.asarray(qf.p_he, dtype=float)}
        if params["double_acting"]:
            pressure["p_crank"] = np.asarray(qf.p_ce, dtype=float)
        p_source = ("model (pressure card)" if params.get("pressure_card") is not None
                    else "model (polytropic cycle)")
    rod_load = np.asarray(quasi_static_forces(theta_g, p_rod).F_x, dtype=float)
    reversal = rod_load_reversal(p_rod)
    if events is None:
        sim = fit.simulation if fit is not None else {}
        events = model_events(params, int(rod_modes if rod_modes is not None else sim.get("rod_modes", 4)),
                              float(sim.get("rtol", 1e-8)))
    t_kept = dataset.time[keep]
    det = detect_impacts(kept_angles.theta, chans[impact_channel], t_kept, kept_angles.revolution,
                         channel=impact_channel, threshold=threshold)
    near, diff = nearest_model_impacts(det.angle_deg, events.all_impact_angles_deg)
    table = S.segment_table(np.degrees(kept_angles.theta), kept_angles.revolution, chans)
    if limits:
        table = S.mark_exceedances(table, limits, len(chans))
    return MonitorData(dataset.source, params, kept_angles, chans, grid, per, mean, pressure, p_source,
                       rod_load, reversal, events, det, near, diff, table, dict(limits or {}), fit,
                       dataset.describe(), warnings)
