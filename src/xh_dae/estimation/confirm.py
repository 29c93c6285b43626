"""When a minimum that does not explain the data is confirmed: model error, not a wrong basin.

A fit whose reduced χ² stays above the noise level is either in a wrong basin or in the right
one with a model that is not the machine. More starts can help only in the first case. The rule
(:func:`confirmed`): the best minimum of a pass is confirmed when its walk along the rod-preload
valley held (:func:`~xh_dae.estimation.valley.walk`: no neighbouring minimum along d·E·I = const
is lower), the known row of wrong minima, *and* two starts from distinct points ended in it
(:func:`confirmations`). Either alone is weak: two starts of one smoothed-signal initialisation
can share a wrong basin, so their agreement alone confirms wrong minima (18 of the recovery
study's 60 fits, when it was the whole rule), and a walk can hold in a wrong basin off the
valley. The cases that showed both are in ``reports/estimation/mismatch/discussion.md``. Where d
and E·I are not both fitted there is no valley to walk, and agreement alone decides.
"""

from __future__ import annotations

import numpy as np

#: two fits end in the same minimum when their reduced χ² agree to this fraction ...
SAME_MINIMUM_CHI2 = 2e-3
#: ... and every target parameter to this fraction of its value (or of its bounds' width near 0)
SAME_MINIMUM_X = 0.01
#: starts closer than this in every target's u did not test the minimum independently
DISTINCT_START_U = 1e-3


def confirmations(pvec, fits) -> int:
    """How many fits from distinct starts ended in the best fit's minimum (the best one included).

    ``fits`` are ``(reduced χ², least-squares result, start u)``. Thresholds:
    :data:`SAME_MINIMUM_CHI2`, :data:`SAME_MINIMUM_X`, :data:`DISTINCT_START_U`.
    """
    if not fits:
        return 0
    chi2_best, best, _ = min(fits, key=lambda f: f[0])
    xb = pvec.values(best.x)
    idx = [pvec.index(t.name) for t in pvec.targets]
    starts = []
    for chi2, res, u0 in fits:
        if abs(chi2 - chi2_best) > SAME_MINIMUM_CHI2 * chi2_best:
            continue
        xv = pvec.values(res.x)
        if not all(abs(xv[t.name] - xb[t.name]) <= SAME_MINIMUM_X * max(abs(xb[t.name]), 1e-3 * (t.upper - t.lower))
                   for t in pvec.targets):
            continue
        u0 = np.asarray(u0, dtype=float)[idx]
        if all(np.max(np.abs(u0 - s)) > DISTINCT_START_U for s in starts):
            starts.append(u0)
    return len(starts)


def confirmed(pvec, fits, walks) -> bool:
    """Whether the best of ``fits`` is confirmed (module doc); ``walks[k]`` is fit k's walk report."""
    if not fits:
        return False
    k = min(range(len(fits)), key=lambda j: fits[j][0])
    walked = walks[k]
    agree = confirmations(pvec, fits) >= 2
    return bool(walked.get("held")) and agree if walked.get("done") else agree
