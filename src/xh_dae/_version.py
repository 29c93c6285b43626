"""The package version, and the versions of the numerical libraries a result depends on.

Kept in a leaf module so that the library (``estimation/batch.py``) and the command-line tools
(``cli/``) record versions the same way without the library importing the application layer.
"""

import sys

__version__ = "0.1.0"


def version_string() -> str:
    """Version of xh-dae and of the numerical libraries it relies on.

    The libraries are imported only when the string is asked for, so that reading
    ``__version__`` from this module costs nothing.
    """
    import casadi
    import numpy
    import pandas
    import scipy

    return (f"xh-dae {__version__} (numpy {numpy.__version__}, scipy {scipy.__version__}, "
            f"casadi {casadi.__version__}, pandas {pandas.__version__}, "
            f"python {sys.version.split()[0]})")
