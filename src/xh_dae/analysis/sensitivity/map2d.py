"""A 2-D map of the jump angles over (k, k2): jumps per revolution and one branch's angle.

The map is a grid of sweeps along k, one per value of k2. Branch names are carried over from the
1-D sweep (:class:`~xh_dae.analysis.sensitivity.data.SensitivityData`) so that a letter means the
same jump in both: first along k2 at the 1-D sweep's naming value of k, then along each row.
Quasi-static rows are vectorised; per-point models run the grid through the parallel runner.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from ...errors import UsageError
from ...parameters import spec
from ..branches import track_branches
from ..jumps import jump_angles
from .assemble import assemble_points
from .data import Map2D, SensitivityData
from .fd import GRID
from .ranges import PYTHON_NAMES, ArgumentNames
from .registry import point_function


def ref_index(values, nominal: float, name_at: str) -> int:
    """The sweep index where branches are named: nearest ``nominal`` if ``name_at`` is ``"nominal"`` and it lies
    in the sweep, else 0."""
    v = np.asarray(values, dtype=float)
    if name_at == "nominal" and v.size and v[0] <= nominal <= v[-1]:
        return int(np.argmin(np.abs(v - nominal)))
    return 0


def compute_map2d(data: SensitivityData, param2: str, values2, letter: str = "A", runner=None, progress=None,
                  model: str = "quasi-static", point: Callable | None = None, model_options: dict | None = None,
                  names: ArgumentNames = PYTHON_NAMES) -> Map2D:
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

    names
        How the caller names ``letter`` in the error (default the keyword ``branch``).

    Raises
    ------
    UsageError
        If branch ``letter`` does not occur anywhere in the map.
    """
    p, param, vals = data.params, data.param, data.values
    v2 = np.asarray(values2, dtype=float)
    n1, n2 = vals.size, v2.size
    ref1 = data.ref
    ref2 = ref_index(v2, float(p[param2]), "nominal")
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
            jr, ex = assemble_points(param, vals, res[i2 * n1:(i2 + 1) * n1])
            rows.append((jr, ex["ok"]))
            errors += [(i2, i1, e) for i1, e in enumerate(ex["errors"]) if e]
        col, ex = assemble_points(param2, v2, [res[i2 * n1 + ref1] for i2 in range(n2)])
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
        row_letters = [letter_of_flat.get(int(col_start[i2]) + m) for m in range(nr)]
        if nr != int(col.counts[i2]) or any(n is None for n in row_letters) or len(set(row_letters)) != nr:
            row_letters = None
        rb = track_branches(jr, ref=ref1, letters=row_letters, valid=ok)
        for br in rb:
            letters.add(br.letter)
            if br.letter == letter:
                theta[i2, br.k] = br.theta
        if progress is not None and runner is None:
            progress(i2 + 1, n2)
    if letter not in letters:
        raise UsageError(f"{names.given(names.branch, letter)}: no branch {letter!r} in the 2-D map",
                         "choose one of: " + ", ".join(sorted(letters)))
    return Map2D(param2, spec(param2).unit, v2, counts, theta, letter, sorted(letters), errors)
