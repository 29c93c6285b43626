"""Convergence studies of the compressor DAE: in the number of rod functions and in the tolerance.

``rod_convergence``
    For N = 1..8 Rayleigh–Ritz functions: the first tip-held (clamped–pinned) natural frequency
    at the rod length L0 against the closed form (βL)² sqrt(EI/(ρA L⁴)), and the rod-tip force of
    the contact-mode DAE over one revolution (peak and RMS) against the N = 8 solution.
``tolerance_convergence``
    For rtol = 1e-6 … 1e-10: the contact-mode outputs (lift-off angles, peak and RMS vertical
    acceleration, peak contact force refined between output points by :func:`refined_peak`)
    against a reference at a tighter tolerance.

Both return plain dicts (rows), printed as tables by ``xh-validate rod`` / ``xh-validate tolerance``.
"""

from __future__ import annotations

import math

import numpy as np

from ..models.dynamic import DynamicModel
from ..physics.rod_modal import clamped_pinned_frequency, tip_held_frequencies


def refined_peak(f) -> float:
    """Largest value of ``f`` on a uniform grid, refined by the parabola through the grid maximum
    and its two neighbours.

    A peak read off the grid moves with the event times by |ḟ| Δt wherever the grid point next
    to it sits on the flank, which is larger than the integration error of the peak itself and
    changes erratically with the tolerance; the parabola's vertex removes that first-order term.
    """
    f = np.asarray(f, dtype=float)
    k = int(np.argmax(f))
    if k == 0 or k == f.size - 1:
        return float(f[k])
    a, b, c = f[k - 1], f[k], f[k + 1]
    den = a - 2.0 * b + c
    return float(b - 0.125 * (c - a) ** 2 / den) if den < 0 else float(b)


def _contact_outputs(params, rod_modes: int, rtol: float, cycles: int, ppr: int) -> dict:
    res = DynamicModel(params, "contact", rod_modes, rtol=rtol).simulate(cycles, ppr)
    s, summ = res.solution, res.summary()
    tip = s["F_rod_tip"]
    return {
        "liftoff_deg": np.sort(np.array(summ["liftoff_angles_deg"])),
        "peak_a_y3": float(np.max(np.abs(s.acceleration("y3")))),
        "rms_a_y3": float(np.sqrt(np.mean(s.acceleration("y3") ** 2))),
        "peak_contact_N": max(refined_peak(s["F_lower"]), refined_peak(s["F_upper"])),
        "peak_tip_N": float(np.max(np.abs(tip))),
        "rms_tip_N": float(np.sqrt(np.mean(tip ** 2))),
        "a_y3": s.acceleration("y3"),
        "steps": res.stats["idas_steps"],
        "ms_per_rev": res.stats["ms_per_rev"],
    }


def rod_convergence(params, n_max: int = 8, rtol: float = 1e-9, cycles: int = 3, ppr: int = 1440) -> dict:
    """Frequency and tip-force convergence in the number of rod functions (module doc)."""
    L0 = params["rod_length_tdc"]
    exact = clamped_pinned_frequency(L0, params)
    runs = {n: _contact_outputs(params, n, rtol, cycles, ppr) for n in range(1, n_max + 1)}
    ref = runs[n_max]
    rows = []
    for n, r in runs.items():
        f = tip_held_frequencies(n, L0, params)
        rows.append({
            "N": n,
            "omega1_rad_s": float(f[0]) if f.size else None,
            "omega1_rel_error": float(f[0] / exact - 1.0) if f.size else None,
            "peak_tip_force_N": r["peak_tip_N"],
            "rms_tip_force_N": r["rms_tip_N"],
            "rms_tip_rel_diff_vs_Nmax": abs(r["rms_tip_N"] / ref["rms_tip_N"] - 1.0),
            "peak_a_y3_m_s2": r["peak_a_y3"],
            "idas_steps": r["steps"],
        })
    return {"omega1_exact_rad_s": exact, "rod_length_m": L0, "n_max": n_max, "rtol": rtol, "rows": rows}


def tolerance_convergence(params, rtols=(1e-6, 1e-7, 1e-8, 1e-9, 1e-10), ref_rtol: float = 1e-11,
                          rod_modes: int = 4, cycles: int = 3, ppr: int = 1440) -> dict:
    """Contact-mode outputs against a tight-tolerance reference (module doc)."""
    ref = _contact_outputs(params, rod_modes, ref_rtol, cycles, ppr)
    rows = []
    for rt in rtols:
        r = _contact_outputs(params, rod_modes, rt, cycles, ppr)
        same = r["liftoff_deg"].size == ref["liftoff_deg"].size
        rows.append({
            "rtol": rt,
            "liftoff_max_error_deg": float(np.max(np.abs(r["liftoff_deg"] - ref["liftoff_deg"]))) if same else math.inf,
            "a_y3_max_error_rel": float(np.max(np.abs(r["a_y3"] - ref["a_y3"])) / ref["peak_a_y3"]),
            "peak_contact_rel_error": abs(r["peak_contact_N"] / ref["peak_contact_N"] - 1.0),
            "idas_steps": r["steps"],
            "ms_per_rev": r["ms_per_rev"],
        })
    return {"reference_rtol": ref_rtol, "rod_modes": rod_modes, "rows": rows,
            "reference_liftoff_deg": ref["liftoff_deg"].tolist()}
