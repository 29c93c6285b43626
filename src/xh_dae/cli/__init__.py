"""Command-line tools: ``xh-sim``, ``xh-report``, ``xh-validate``, ``xh-fit``, ``xh-synth``.

Imports. A tool's module (an entry point of ``[project.scripts]``) and :mod:`.common` import at
module level only what building the parser and reporting an error need: the standard library,
:mod:`xh_dae.errors`, :mod:`xh_dae._version`, :mod:`.common` and light helpers such as
:mod:`xh_dae.io`. The library's heavy modules (estimation and solvers, plotting with
Matplotlib, Dask) are imported inside the functions that use them, so that ``xh-fit --help``,
``--version`` and a bad option answer without loading them: importing all that a fit needs takes
more than twice as long as importing :mod:`xh_dae.cli.fit` alone (``python -X importtime``).
NumPy, SciPy, pandas and CasADi are loaded either way, by the package's own quick-start
exports (:mod:`xh_dae`). The helper modules that only such a
function imports (:mod:`.batch_files`, :mod:`.sensitivity_options`) import the library at their
top.
"""
