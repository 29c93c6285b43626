"""dθ_j/dk of the quasi-static jump angles by central finite differences, to check the AD.

The central difference (θ(k + h) − θ(k − h)) / 2h, with the roots θ(k ± h) refined to 1e-14 rad
(the round-off floor of F_n) by bracketing around θ(k) ± |dθ/dk| h. **Step**: the central difference
has truncation error ~ (h/δ)² where δ is the distance along k to the nearest fold (there
θ ~ √|k* − k| and dθ/dk → ∞), and round-off error ~ 1e-14 rad / (h |dθ/dk|). So

    h = clip(η · min(|δ|, S),  η_min · S,  η · S),     η = 1e-4,  η_min = 1e-7,

with δ estimated at each root from the fold normal form, δ ≈ F_θ² / (2 F_θθ F_k)
(:func:`~xh_dae.analysis.branches.fold_offset`, second derivatives by CasADi), and S the
scale of the sweep (:func:`~xh_dae.analysis.sensitivity.ranges.sweep_scale`). Away from folds
h = 1e-4 S (5e-8 m for the default 0–0.5 mm sweep); next to a fold h shrinks with δ, so the
relative difference stays ~1e-8 at the sweep point 4 µm before the C/D merge.

:func:`relative_difference` is the comparison, for every model.
"""

from __future__ import annotations

import numpy as np

from ...physics.forces import guide_normal_force
from ...numerics.roots import refine_brackets
from ..branches import fn_second_partials, fold_offset
from ..jumps import JumpAngles

#: root tolerance of every jump angle in the report [rad] (the round-off floor of F_n)
ROOT_XTOL = 1e-14
#: crank-angle grid of the root scan
GRID = 720
#: FD step factors (module doc)
FD_ETA, FD_ETA_MIN = 1e-4, 1e-7
#: the step rule in one line (``summary.json``)
FD_STEP_RULE = "h = clip(1e-4*min(|delta|, S), 1e-7*S, 1e-4*S), delta = F_t^2/(2 F_tt F_k)"
#: acceptance threshold of the AD-vs-FD relative difference for the quasi-static model
AD_FD_TARGET = 1e-5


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
    not change sign across it) and refined to ``xtol`` by :func:`~xh_dae.numerics.roots.refine_brackets`.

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
