"""Where the workbook reads its data and writes its outputs, whatever the working directory.

* :func:`repo_root` - the repository this package is installed from (editable install), found from
  this file; ``REGEN_REPO_DIR`` overrides.
* :func:`data_dir` - ``data/`` of the repository (``REGEN_DATA_DIR`` overrides).
* :func:`runs_dir` - ``runs/`` of the repository (``REGEN_RUNS_DIR`` overrides): every figure under
  ``runs/figures``, every table as CSV directly in ``runs/``.
* :func:`output_dir` - a notebook's ``out_dir`` parameter resolved: ``""`` is :func:`runs_dir`, a
  relative path is taken from the repository root, never from the notebook's folder.
"""
from __future__ import annotations

import os
from pathlib import Path


def repo_root() -> Path:
    """The repository root (the folder holding ``lib/``, ``data/``, ``notebooks/``)."""
    env = os.environ.get("REGEN_REPO_DIR")
    return Path(env).resolve() if env else Path(__file__).resolve().parents[2]


def data_dir() -> Path:
    """The repository's ``data/`` folder (``REGEN_DATA_DIR`` overrides)."""
    env = os.environ.get("REGEN_DATA_DIR")
    d = Path(env) if env else repo_root() / "data"
    if not d.is_dir():
        raise FileNotFoundError(f"data folder not found at {d}; set REGEN_DATA_DIR to the repository's data/")
    return d


def runs_dir() -> Path:
    """The repository's ``runs/`` folder (``REGEN_RUNS_DIR`` overrides); not created here."""
    env = os.environ.get("REGEN_RUNS_DIR")
    return Path(env).resolve() if env else repo_root() / "runs"


def output_dir(out_dir: str | os.PathLike = "") -> Path:
    """A notebook's output folder, created: ``""`` is :func:`runs_dir`; relative paths start at the repo root."""
    d = Path(out_dir) if str(out_dir) else runs_dir()
    if not d.is_absolute():
        d = repo_root() / d
    d.mkdir(parents=True, exist_ok=True)
    return d


def notebook_dir() -> Path:
    """The repository's ``notebooks/`` folder."""
    return repo_root() / "notebooks"
