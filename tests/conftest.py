"""Shared fixtures. The numba cache makes the first test pay the compile once.

Everything the tests and the notebooks under nbval write goes to a temporary ``runs`` folder
(``REGEN_RUNS_DIR``), never into the repository's ``runs/`` that ``make run`` fills. The cached
thesis studies stay in the repository's ``runs/.cache``: they are keyed by a hash of the package's
source and data, so a cached result is the one this code computes.
"""
import os
import shutil
import tempfile

import numpy as np
import pytest

from regen_suspension import paths

if "REGEN_RUNS_DIR" not in os.environ:  # set before nbval starts the notebooks' kernels, which inherit it
    os.environ.setdefault("REGEN_CACHE_DIR", str(paths.cache_dir()))
    _TMP_RUNS = tempfile.mkdtemp(prefix="regen-test-runs-")
    os.environ["REGEN_RUNS_DIR"] = _TMP_RUNS
else:
    _TMP_RUNS = None

import regen_suspension as rs  # noqa: E402


def pytest_sessionfinish(session, exitstatus):
    if _TMP_RUNS:
        shutil.rmtree(_TMP_RUNS, ignore_errors=True)


@pytest.fixture(scope="session")
def city():
    return rs.city_road()


@pytest.fixture(scope="session")
def rng():
    return np.random.default_rng(20261213)
