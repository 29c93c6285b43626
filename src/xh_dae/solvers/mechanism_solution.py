"""The solution of a mechanism DAE on its output grid, as arrays and as a pandas DataFrame."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import pandas as pd

from ..errors import ParameterError


@dataclass
class MechanismSolution:
    """Arrays on the output grid (one row per output time).

    Attributes
    ----------
    t : ndarray (N,)
        Output times (s).
    q, v, a : ndarray (N, n)
        Coordinates, velocities, accelerations.
    lam : ndarray (N, m)
        Lagrange multipliers (reaction forces), one column per constraint.
    aux : ndarray (N, ns)
        Extra states.
    outputs : dict of str to ndarray (N,)
        Named outputs.
    g, gdot : ndarray (N, m)
        Position and velocity constraint residuals (the drift).
    coordinate_names, constraint_names, state_names : list of str
    parameters : dict
        Parameter values used.
    stats : dict
        IDAS statistics (``nsteps``, ``wall_s``, ...), ``compiled`` and the initial-value
        projection (``init``: largest changes ``dq``, ``dv``).
    """

    t: np.ndarray
    q: np.ndarray
    v: np.ndarray
    a: np.ndarray
    lam: np.ndarray
    aux: np.ndarray
    outputs: dict[str, np.ndarray]
    g: np.ndarray
    gdot: np.ndarray
    coordinate_names: list[str]
    constraint_names: list[str]
    state_names: list[str]
    parameters: dict[str, float] = field(default_factory=dict)
    stats: dict = field(default_factory=dict)

    @property
    def drift(self) -> float:
        """Largest position-constraint residual max |g| over the grid (units of g)."""
        return float(np.max(np.abs(self.g))) if self.g.size else 0.0

    @property
    def velocity_drift(self) -> float:
        """Largest velocity-constraint residual max |dg/dt| over the grid."""
        return float(np.max(np.abs(self.gdot))) if self.gdot.size else 0.0

    def _col(self, names, arr, name, what):
        if name not in names:
            raise ParameterError(f"unknown {what} {name!r}",
                                 f"available: {', '.join(names) or 'none'}")
        return arr[:, names.index(name)]

    def position(self, name: str) -> np.ndarray:
        """Coordinate ``name`` over time."""
        return self._col(self.coordinate_names, self.q, name, "coordinate")

    def velocity(self, name: str) -> np.ndarray:
        """Velocity of coordinate ``name`` over time."""
        return self._col(self.coordinate_names, self.v, name, "coordinate")

    def acceleration(self, name: str) -> np.ndarray:
        """Acceleration of coordinate ``name`` over time."""
        return self._col(self.coordinate_names, self.a, name, "coordinate")

    def multiplier(self, name: str) -> np.ndarray:
        """Multiplier (reaction force) of constraint ``name`` over time."""
        return self._col(self.constraint_names, self.lam, name, "constraint")

    def __getitem__(self, name: str) -> np.ndarray:
        """An output, coordinate, extra state or multiplier by name (in that order)."""
        if name in self.outputs:
            return self.outputs[name]
        if name in self.coordinate_names:
            return self.position(name)
        if name in self.state_names:
            return self.aux[:, self.state_names.index(name)]
        if name in self.constraint_names:
            return self.multiplier(name)
        raise KeyError(f"{name!r} is not an output, coordinate, state or constraint; "
                       f"outputs: {', '.join(self.outputs) or 'none'}")

    def to_dataframe(self):
        """All arrays as a pandas DataFrame.

        Columns: ``t``, then per coordinate ``c``: ``c``, ``d(c)/dt``, ``d2(c)/dt2``; per
        constraint ``k``: ``lambda(k)``; the extra states; the outputs.
        """
        cols = {"t": self.t}
        for i, c in enumerate(self.coordinate_names):
            cols[c] = self.q[:, i]
        for i, c in enumerate(self.coordinate_names):
            cols[f"d({c})/dt"] = self.v[:, i]
        for i, c in enumerate(self.coordinate_names):
            cols[f"d2({c})/dt2"] = self.a[:, i]
        for i, k in enumerate(self.constraint_names):
            cols[f"lambda({k})"] = self.lam[:, i]
        for i, s in enumerate(self.state_names):
            cols[s] = self.aux[:, i]
        cols.update(self.outputs)
        return pd.DataFrame(cols)
