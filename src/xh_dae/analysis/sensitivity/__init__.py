"""Sensitivity of the jump angles to a swept parameter: the computation behind ``xh-report sensitivity``.

The pipeline, one module a step:

``ranges``              the sweep values: ranges, defaults, validation, pinned followers, FD scale
``sweep``               :func:`compute_sensitivity`, vectorised or point by point
``fd``                  quasi-static dθ/dk by central finite differences (the check of the AD)
``registry``            point functions by model name, their options, the AD-vs-FD targets
``quasi_static_point``  the quasi-static model at one sweep value
``dae_point``           the DAE at one sweep value: AD by IDAS sensitivities, FD, switches
``dae_run``             one DAE simulation on a point's output window, its event signals
``dae_events``          the jumps of a DAE run on the Hermite interpolant, and their derivatives
``assemble``            per-point results into flat arrays; switches between neighbouring points
``map2d``               the 2-D map over (k, k2)
``data``                :class:`SensitivityData`, what the report renders (:meth:`~SensitivityData.to_summary`)

Branch following and births/deaths are :mod:`xh_dae.analysis.branches`; the report that renders
the data is :mod:`xh_dae.reports.sensitivity`; the command-line options are
:mod:`xh_dae.cli.sensitivity_options`.
"""

from .data import Map2D, SensitivityData
from .map2d import compute_map2d
from .ranges import PYTHON_NAMES, ArgumentNames, SweepRange, default_range, sweep_scale
from .registry import MODELS, POINT_MODELS, point_function
from .sweep import compute_sensitivity

__all__ = ["MODELS", "POINT_MODELS", "PYTHON_NAMES", "ArgumentNames", "Map2D", "SensitivityData", "SweepRange",
           "compute_map2d", "compute_sensitivity", "default_range", "point_function", "sweep_scale"]
