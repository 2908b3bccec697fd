"""Shared fixtures, the two tiers, and the one full run of every chapter notebook.

Everything the tests and the notebooks under nbval write goes to a temporary ``runs`` folder
(``REGEN_RUNS_DIR``), never into the repository's ``runs/`` that ``make run`` fills. The cached
thesis studies stay in the repository's ``runs/.cache``: they are keyed by a hash of the package's
source and data, so a cached result is the one this code computes.

**One full run per notebook.** nbval runs each chapter notebook in full (``testpaths`` puts the
notebooks first). Each notebook's kernel writes through its own staging folder, as ``make run``
does, and when its last cell has run the executed cells are kept as ``make run`` keeps them
(:func:`chapter_outputs`): the executed notebook and its HTML export in ``CHAPTER_RUNS``, the
figures and tables published there by :func:`regen_suspension.workflow.batch.publish`. The tests of
``test_notebook_outputs.py`` read that folder instead of running the notebooks again.
"""
import copy
import os
import shutil
import tempfile
from pathlib import Path

import numpy as np
import pytest

from regen_suspension import paths

if "REGEN_RUNS_DIR" not in os.environ:  # set before nbval starts the notebooks' kernels, which inherit it
    os.environ.setdefault("REGEN_CACHE_DIR", str(paths.cache_dir()))
    _TMP_RUNS = tempfile.mkdtemp(prefix="regen-test-runs-")
    os.environ["REGEN_RUNS_DIR"] = _TMP_RUNS
else:
    _TMP_RUNS = None
if os.environ.get("PYTEST_XDIST_WORKER"):  # a worker of make test's two: a runs folder of its own in the session's
    _own = Path(os.environ["REGEN_RUNS_DIR"]) / os.environ["PYTEST_XDIST_WORKER"]
    _own.mkdir(parents=True, exist_ok=True)
    os.environ["REGEN_RUNS_DIR"] = str(_own)

import regen_suspension as rs  # noqa: E402


#: test files that run notebooks or a browser: all of their tests are in the slow tier
SLOW_FILES = {"test_notebook_outputs.py", "test_browser.py"}
#: test files that read the chapter notebooks' nbval run: those of their tests that take the ``made`` fixture run in
#: the same worker as the notebooks, after them
CHAPTER_FILES = {"test_notebook_outputs.py"}
#: where the chapter notebooks' nbval run is kept as ``make run`` would write it
CHAPTER_RUNS = Path(os.environ["REGEN_RUNS_DIR"]) / "chapters"
_CELLS = {}  # nbval's notebook collector -> its cell items, in order
_OUTPUTS = {}  # cell item -> the outputs it produced
_DONE = set()  # chapter names whose every cell ran


def _is_cell(item) -> bool:
    return item.path.suffix == ".ipynb" and hasattr(item, "test_outputs")


def pytest_collection_modifyitems(config, items):
    """The slow tier (``pytest -m slow``; ``make test-fast`` leaves it out): nbval's notebook cells and SLOW_FILES.

    Under ``pytest -n 2 --dist loadgroup`` (``make test``) the notebooks' cells and the tests that read
    their run (:data:`CHAPTER_FILES`, the tests taking ``made``) are one group, run in order by one worker;
    the other tests share both workers.
    """
    for item in items:
        if item.path.suffix == ".ipynb" or item.path.name in SLOW_FILES:
            item.add_marker(pytest.mark.slow)
        if item.path.suffix == ".ipynb" or (item.path.name in CHAPTER_FILES and "made" in item.fixturenames):
            item.add_marker(pytest.mark.xdist_group("chapters"))
        if _is_cell(item):
            _CELLS.setdefault(item.parent, []).append(item)
    if _CELLS and not config.pluginmanager.has_plugin("regen-chapter-run"):
        config.pluginmanager.register(_ChapterRun(), "regen-chapter-run")


class _ChapterRun:
    """Hooks on nbval's cells, registered as a plugin: this conftest's own hooks reach only ``tests/``."""

    @pytest.hookimpl(tryfirst=True)
    def pytest_runtest_setup(self, item):
        """Before a notebook's kernel starts (at its first cell): its outputs go to its own staging folder."""
        if _is_cell(item) and _CELLS[item.parent][0] is item:
            stage = CHAPTER_RUNS / ".staging" / item.path.stem
            shutil.rmtree(stage, ignore_errors=True)
            stage.mkdir(parents=True)
            os.environ["REGEN_RUNS_DIR"] = str(stage)  # the kernel inherits it; out_dir = "" means this folder

    @pytest.hookimpl(hookwrapper=True)
    def pytest_runtest_makereport(self, item, call):
        yield
        if not _is_cell(item):
            return
        if call.when == "call":
            _OUTPUTS[item] = copy.deepcopy(item.test_outputs or [])
        elif call.when == "teardown" and _CELLS[item.parent][-1] is item:
            os.environ["REGEN_RUNS_DIR"] = str(CHAPTER_RUNS.parent)
            _keep_chapter(item.parent)


def _keep_chapter(collector) -> None:
    """The notebook of ``collector`` with the outputs nbval's run gave, kept as ``make run`` keeps it."""
    import nbformat

    from regen_suspension.workflow import batch

    name = collector.path.stem
    items = _CELLS[collector]
    ran = {id(it.cell): _OUTPUTS.get(it) for it in items}
    nb = copy.deepcopy(collector.nb)
    count = 0
    for original, cell in zip(collector.nb.cells, nb.cells):
        if id(original) in ran:
            count += 1
            cell.outputs = ran[id(original)] or []
            cell.execution_count = count
    stage = CHAPTER_RUNS / ".staging" / name
    executed = CHAPTER_RUNS / f"{name}.ipynb"
    text = nbformat.writes(nb).replace(str(stage), str(CHAPTER_RUNS))  # as batch.execute(moved=...) does
    executed.write_text(text, encoding="utf-8")
    batch.export_html(executed)
    batch.publish(stage, CHAPTER_RUNS, name)
    try:
        (CHAPTER_RUNS / ".staging").rmdir()  # once the last notebook's stage is gone, as batch.main leaves it
    except OSError:
        pass
    if all(it in _OUTPUTS for it in items):
        _DONE.add(name)


def chapter_outputs(names) -> Path | None:
    """``CHAPTER_RUNS`` if nbval ran every cell of every chapter in ``names`` in this session, else None."""
    return CHAPTER_RUNS if set(names) <= _DONE else None


def pytest_sessionfinish(session, exitstatus):
    if _TMP_RUNS:
        shutil.rmtree(_TMP_RUNS, ignore_errors=True)


@pytest.fixture(scope="session")
def city():
    return rs.city_road()


@pytest.fixture(scope="session")
def rng():
    return np.random.default_rng(20261213)
