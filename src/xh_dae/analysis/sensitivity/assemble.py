"""Per-point results of a sweep, assembled into flat arrays over all jumps, and switches flagged.

A per-point sweep returns one dict per sweep value (the protocol of
:mod:`~xh_dae.analysis.sensitivity.registry`). :func:`assemble_points` stacks them into one
:class:`~xh_dae.analysis.jumps.JumpAngles` (jumps of each point sorted by crank angle, as the
vectorised sweep has them) plus per-jump and per-point arrays; a point that failed, or returned
something malformed, is recorded with its error. :func:`flag_neighbour_switches` marks the jumps
on both sides of a change of the event sequence.
"""

from __future__ import annotations

import itertools
import math

import numpy as np

from ...physics.rodload import ROD_LOAD_FIELDS
from ..jumps import JumpAngles

TWO_PI = 2.0 * math.pi


def assemble_points(param: str, values, results) -> tuple[JumpAngles, dict]:
    """Flat :class:`JumpAngles` (and FD, rod load, status) from per-point results.

    Parameters
    ----------
    results
        One :class:`~xh_dae.parallel.PointResult` per value.

    Returns
    -------
    (JumpAngles, dict)
        The jumps, and ``fd``, ``h``, ``near_switch``, ``switch_reason`` (per jump; and
        ``fd_resolution`` if any point reported it), ``ok``, ``errors``, ``seconds``, ``rod_load``,
        ``signatures``, ``info`` (per point) and ``flags`` (whether the model reports switches).
    """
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
