"""Shared fixtures: parameter sets, a headless Matplotlib, and a compile cache for the session.

Compiled model code goes to ``$XH_DAE_CACHE_DIR``: for the test session that is a fresh folder
under pytest's temporary directory, so a run compiles and loads the same way on a fresh machine
(CI) as on a developer's, whatever the machine's cache holds, and leaves that cache alone. Each
model is compiled once per run: the pytest-xdist workers of a run share the folder (the compile
cache locks a compilation and renames its library into place, so concurrent workers are safe).
An ``XH_DAE_CACHE_DIR`` set by the user is kept, so ``XH_DAE_CACHE_DIR=~/.cache/xh-dae pytest``
reuses the machine's cache on purpose. A module may
still set the variable for its own tests (``test_mechanism.py`` and ``test_sensitivity_dae.py``
check the files in their cache).

Single-file fits (``xh-fit FILE``) run on one worker process per CPU by default; the test
session sets ``$XH_DAE_WORKERS`` to 1 (unless the user set it) because pytest-xdist already keeps
every core busy and the fit is the same either way. The tests of the parallel fit ask for
workers explicitly."""

import importlib.util
import os
import sys
from pathlib import Path

import pytest

from xh_dae.parameters import load_parameter_set
from xh_dae.solvers.compile import CACHE_ENV


@pytest.fixture(scope="session")
def default_params():
    return load_parameter_set("default")


@pytest.fixture(scope="session")
def hydrogen_params():
    return load_parameter_set("hydrogen")


@pytest.fixture(autouse=True, scope="session")
def _headless_matplotlib():
    os.environ.setdefault("MPLBACKEND", "Agg")
    yield


@pytest.fixture(autouse=True, scope="session")
def _session_compile_cache(tmp_path_factory):
    """Point ``$XH_DAE_CACHE_DIR`` at a session folder unless the user set it (module doc)."""
    if os.environ.get(CACHE_ENV):
        yield
        return
    base = tmp_path_factory.getbasetemp()
    if os.environ.get("PYTEST_XDIST_WORKER"):
        base = base.parent  # one folder for every worker of the run: each model compiles once
    cache = base / "xh-dae-cache"
    cache.mkdir(exist_ok=True)
    with pytest.MonkeyPatch.context() as mp:
        mp.setenv(CACHE_ENV, str(cache))
        yield


@pytest.fixture(autouse=True, scope="session")
def _fits_in_process():
    """``$XH_DAE_WORKERS=1`` for the session unless the user set it (module doc)."""
    if os.environ.get("XH_DAE_WORKERS") is not None:
        yield
        return
    with pytest.MonkeyPatch.context() as mp:
        mp.setenv("XH_DAE_WORKERS", "1")
        yield


def load_study_script(name: str):
    """Import ``estimation/<name>.py`` (a script, not a package module) as module ``name``."""
    path = Path(__file__).resolve().parents[1] / "estimation" / f"{name}.py"
    spec = importlib.util.spec_from_file_location(name, path)
    mod = importlib.util.module_from_spec(spec)
    sys.modules[name] = mod
    spec.loader.exec_module(mod)
    return mod
