"""Papermill sweeps: one chapter notebook over a grid of its parameters (``make sweep SPEC=...``).

``python -m regen_suspension.workflow.papermill_sweep SPEC.yaml [--workers N]`` runs every case of the spec, each in its
own kernel, and writes into the spec's output folder::

    results.csv                 one row per case: case_id, parameters, metrics, status, error,
                                duration_s, compute_s, attempts, version, commit
    cases/<case_id>/notebook.ipynb   the executed notebook (kept when a cell fails)
    cases/<case_id>/metrics.json     the headline numbers the notebook wrote (``metrics_path``)
    cases/<case_id>/status.json      how the case ended
    cases/<case_id>/figures/         the figures it saved (its ``out_dir``)
    cases/<case_id>/case.log         what its process and its kernel printed while it ran
    workers.log                      what the workers' processes printed outside their cases

The spec (YAML, read with ``yaml.safe_load``)::

    notebook: 04_energy_regeneration   # a chapter notebook's name, or a path (relative to the spec)
    output: runs/sweeps/ch4            # relative paths start at the repository root
    parameters:                        # the product of these lists (a scalar is held fixed) ...
      speed_kmh: [10, 20, 30]
      damper: [continuous_asymmetric, continuous_symmetric]
    rows:                              # ... and/or explicit cases, each a dict of parameters
      - {speed_kmh: 50, re_ohm: 80.0}
    workers: 2                         # optional; --workers overrides; default: the number of cores
    cells: headline                    # optional: "all" (default), or only up to the cell tagged "metrics"
    kernel: python3                    # optional
    timeout_s: 1800                    # optional, per cell

Before anything runs every case is checked against the notebook's ``parameters`` cell
(:func:`regen_suspension.workflow.batch.validate`): a misspelt name, a wrong type or a value out of range
stops the sweep with a message naming it. ``out_dir`` and ``metrics_path`` are set by the runner.

A case is identified by a hash of its parameters, the notebook's content and ``cells``: a rerun of
the same spec runs only the cases that are missing or failed, and a changed notebook runs again.
Every file is written atomically, so an interrupted sweep (Ctrl-C, a killed process) loses nothing
that finished. Each worker runs its cases one after another in a child process of its own
(papermill changes the working directory, which threads must not), which imports papermill once
(0.5-0.6 s of a core; a case's overhead over its own compute fell from 1.4-1.9 to 1.0-1.1 s, 8 cases
on 2 workers), and each case starts a kernel of its own; a process that dies is replaced at the next
case. A kernel that fails to start ("Kernel didn't respond", "Kernel died before replying", a port
already in use) is retried at most twice, an error raised by a cell of the notebook (or the death of
the process running the case) is not. The exit status is 1 when any case failed, 2 for a bad spec.
"""
from __future__ import annotations

import argparse
import hashlib
import itertools
import json
import os
import subprocess
import sys
import threading
import time
from concurrent.futures import ThreadPoolExecutor, as_completed
from dataclasses import dataclass, field
from importlib.metadata import PackageNotFoundError, version
from pathlib import Path

import pandas as pd

from ..parameters import ParameterError
from ..paths import repo_root, writable_dir, write_atomic
from .batch import NOTEBOOK_DIR, ParameterNameError, validate
from .papermill_case import EXIT_KERNEL_START, LOG, trimmed

SPEC_KEYS = ("notebook", "output", "parameters", "rows", "workers", "cells", "kernel", "timeout_s")
RUNNER_PARAMETERS = ("out_dir", "metrics_path")
CELLS = ("all", "headline")
METRICS_TAG = "metrics"
MAX_RETRIES = 2  # kernel start-up failures only
CHILD = Path(__file__).with_name("papermill_case.py")  # runs a worker's cases, one after another


class SpecError(ValueError):
    """A sweep spec that cannot be run (names the key and what is allowed)."""


@dataclass
class Spec:
    path: Path
    notebook: Path
    output: Path
    cases: list = field(default_factory=list)
    workers: int | None = None
    cells: str = "all"
    kernel: str = "python3"
    timeout_s: float | None = None


def _resolve(base: Path, p) -> Path:
    p = Path(str(p)).expanduser()
    return p if p.is_absolute() else (base / p)


def load_spec(path) -> Spec:
    """Read and check a sweep spec; every case is validated against the notebook's parameters cell."""

    import yaml

    path = Path(path).resolve()
    if not path.is_file():
        raise SpecError(f"spec {path}: no such file")
    with open(path, encoding="utf-8") as fh:
        try:
            raw = yaml.safe_load(fh)
        except yaml.YAMLError as exc:
            mark = getattr(exc, "problem_mark", None)
            where = f" at line {mark.line + 1}, column {mark.column + 1}" if mark else ""
            problem = getattr(exc, "problem", None) or str(exc).splitlines()[0]
            raise SpecError(f"spec {path.name}: not valid YAML{where}: {problem}") from None
    if not isinstance(raw, dict):
        raise SpecError(f"spec {path}: must be a YAML mapping with keys {list(SPEC_KEYS)}")
    unknown = sorted(set(raw) - set(SPEC_KEYS))
    if unknown:
        raise SpecError(f"spec {path.name}: unknown key(s) {unknown}; allowed: {list(SPEC_KEYS)}")
    for key in ("notebook", "output"):
        if not raw.get(key):
            raise SpecError(f"spec {path.name}: '{key}' is required")
    nb = str(raw["notebook"])
    notebook = (NOTEBOOK_DIR / f"{nb}.ipynb") if "/" not in nb and not nb.endswith(".ipynb") else _resolve(path.parent, nb)
    if not notebook.is_file():
        raise SpecError(f"spec {path.name}: notebook = {nb!r}: no such notebook ({notebook})")
    cells = raw.get("cells", "all")
    if cells not in CELLS:
        raise SpecError(f"spec {path.name}: cells = {cells!r}: must be one of {list(CELLS)}")
    workers = raw.get("workers")
    if workers is not None and (not isinstance(workers, int) or isinstance(workers, bool) or workers < 1):
        raise SpecError(f"spec {path.name}: workers = {workers!r}: must be an integer >= 1")
    timeout = raw.get("timeout_s")
    if timeout is not None and (not isinstance(timeout, (int, float)) or timeout <= 0):
        raise SpecError(f"spec {path.name}: timeout_s = {timeout!r}: must be a number of seconds > 0")
    grid = raw.get("parameters") or {}
    rows = raw.get("rows") or []
    if not isinstance(grid, dict):
        raise SpecError(f"spec {path.name}: parameters must be a mapping of name: list of values")
    if not isinstance(rows, list) or not all(isinstance(r, dict) for r in rows):
        raise SpecError(f"spec {path.name}: rows must be a list of mappings name: value")
    cases = []
    if grid:
        names = list(grid)
        values = [v if isinstance(v, list) else [v] for v in grid.values()]
        for name, v in zip(names, values):
            if not v:
                raise SpecError(f"spec {path.name}: parameters.{name} = []: give at least one value")
        cases += [dict(zip(names, combo)) for combo in itertools.product(*values)]
    cases += [dict(r) for r in rows]
    if not cases:
        raise SpecError(f"spec {path.name}: no cases; give 'parameters' (a grid) and/or 'rows'")
    checked = []
    for c in cases:
        reserved = sorted(set(c) & set(RUNNER_PARAMETERS))
        if reserved:
            raise SpecError(f"spec {path.name}: {reserved} set by the runner (each case's own folder); remove them")
        try:
            checked.append(validate(notebook, c))  # names, types and ranges, before any kernel starts
        except (ParameterNameError, ParameterError) as exc:
            raise type(exc)(f"spec {path.name}, case {len(checked) + 1} of {len(cases)} {c}: {exc}") from None
    if cells == "headline":
        _trimmed(notebook)  # the notebook must have a cell tagged "metrics"
    return Spec(path, notebook, _resolve(repo_root(), raw["output"]).resolve(), checked, workers, cells,
                str(raw.get("kernel", "python3")), timeout)


def _trimmed(notebook: Path) -> dict:
    """The notebook's JSON up to and including its first cell tagged ``metrics``."""

    try:
        return trimmed(Path(notebook))
    except ValueError as exc:
        raise SpecError(f"cells = 'headline': {exc}") from None


def case_id(params: dict, notebook: Path, cells: str = "all") -> str:
    """Identity of a case: its parameters, the notebook's content and the cells run."""
    h = hashlib.sha256()
    h.update(json.dumps(params, sort_keys=True).encode())
    h.update(Path(notebook).read_bytes())
    h.update(cells.encode())
    return h.hexdigest()[:16]


def provenance() -> dict:
    """The package version and the git commit (``+dirty`` when lib/ or notebooks/ have uncommitted changes)."""

    try:
        ver = version("regen-suspension")
    except PackageNotFoundError:
        ver = "unknown"
    root = repo_root()
    try:
        commit = subprocess.run(["git", "-C", str(root), "rev-parse", "HEAD"], capture_output=True, text=True,
                                check=True, timeout=10).stdout.strip()
        dirty = subprocess.run(["git", "-C", str(root), "status", "--porcelain", "--", "lib", "notebooks", "data"],
                               capture_output=True, text=True, timeout=10).stdout.strip()
        commit += "+dirty" if dirty else ""
    except (OSError, subprocess.SubprocessError):
        commit = "unknown"
    return {"version": ver, "commit": commit}


# ----------------------------------------------------------------- the sweep


class _CaseProcesses:
    """A case process (``papermill_case.py --serve``) per worker thread, started at the thread's first case.

    A process that dies (a crash, a kill) is replaced at the next case. :meth:`close` lets every process finish
    and exit; :meth:`terminate` stops them at once.
    """

    def __init__(self, log: Path):
        self.log = log  # what a process prints outside its cases (its start-up)
        self._local = threading.local()
        self._all: set = set()
        self._lock = threading.Lock()

    def run(self, job: Path) -> tuple[dict | None, int | None]:
        """The case of ``job``: its result line's json, or None and the process's exit status if it died."""
        proc = getattr(self._local, "proc", None)
        if proc is None or proc.poll() is not None:
            with open(self.log, "a") as err:
                proc = subprocess.Popen([sys.executable, str(CHILD), "--serve"], stdin=subprocess.PIPE,
                                        stdout=subprocess.PIPE, stderr=err, text=True, bufsize=1)
            self._local.proc = proc
            with self._lock:
                self._all.add(proc)
        try:
            proc.stdin.write(f"{job}\n")
            proc.stdin.flush()
            for line in proc.stdout:
                if line.startswith("SWEEP-RESULT "):
                    return json.loads(line[len("SWEEP-RESULT "):]), None
        except (OSError, ValueError):  # a closed pipe: it died
            pass
        self._local.proc = None
        return None, proc.wait()

    def terminate(self):
        with self._lock:
            for proc in self._all:
                proc.terminate()

    def close(self):
        with self._lock:
            procs, self._all = list(self._all), set()
        for proc in procs:
            try:
                proc.stdin.close()  # its loop ends
            except OSError:
                pass
        for proc in procs:
            try:
                proc.wait(timeout=30)
            except subprocess.TimeoutExpired:
                proc.kill()
                proc.wait()


def _last_line(path: Path) -> str:
    try:
        lines = path.read_text(errors="replace").strip().splitlines()
    except OSError:
        return ""
    return lines[-1] if lines else ""


def _run_case(spec: Spec, params: dict, cid: str, meta: dict, stop: threading.Event, procs: _CaseProcesses) -> dict:
    folder = spec.output / "cases" / cid
    folder.mkdir(parents=True, exist_ok=True)
    (folder / "metrics.json").unlink(missing_ok=True)  # a failed earlier attempt's numbers must not survive
    job = folder / ".job.json"
    write_atomic(job, json.dumps({"folder": str(folder), "notebook": str(spec.notebook), "params": params,
                                  "cells": spec.cells, "kernel": spec.kernel, "timeout_s": spec.timeout_s}))
    t0 = time.perf_counter()
    attempts, result = 0, {"status": "failed", "error": "not run", "compute_s": None}
    while attempts <= MAX_RETRIES and not stop.is_set():
        attempts += 1
        (folder / LOG).unlink(missing_ok=True)  # an earlier attempt's, or an earlier sweep's
        result, died = procs.run(job)
        if result is None:
            result = {"status": "failed", "compute_s": None, "exit": died,
                      "error": (_last_line(folder / LOG) or f"the case process ended, exit status {died} "
                                f"(see {procs.log.name})")[:2000]}
        if result.pop("exit", None) != EXIT_KERNEL_START:
            break
        result["error"] = f"kernel start failed (attempt {attempts}): {result['error']}"
    metrics = {}
    if result["status"] == "ok":
        try:
            metrics = json.loads((folder / "metrics.json").read_text())
        except (OSError, ValueError):
            metrics = {}
    status = {"case_id": cid, "params": params, "metrics": metrics, "status": result["status"],
              "error": result["error"], "duration_s": round(time.perf_counter() - t0, 3),
              "compute_s": result["compute_s"], "attempts": attempts, **meta}
    if not stop.is_set() or result["status"] == "ok":
        write_atomic(folder / "status.json", json.dumps(status, indent=1))
    job.unlink(missing_ok=True)
    return status


def _load_status(folder: Path) -> dict | None:
    try:
        return json.loads((folder / "status.json").read_text())
    except (OSError, ValueError):
        return None


def results_table(spec: Spec, ids: list[str]):
    """The sweep's results, one row per case of the spec (cases not run yet have status 'missing')."""

    rows = []
    for params, cid in zip(spec.cases, ids):
        st = _load_status(spec.output / "cases" / cid)
        row = {"case_id": cid, **params}
        if st is None:
            row |= {"status": "missing", "error": ""}
        else:
            row |= {(f"metric_{k}" if k in row else k): v for k, v in st["metrics"].items()}
            row |= {k: st[k] for k in ("status", "error", "duration_s", "compute_s", "attempts", "version", "commit")}
        rows.append(row)
    return pd.DataFrame(rows)


def _write_results(spec: Spec, ids: list[str]):
    df = results_table(spec, ids)
    write_atomic(spec.output / "results.csv", df.to_csv(index=False))
    return df


def run_sweep(spec: Spec, workers: int | None = None, progress: bool = True, log=print):
    """Run the cases of ``spec`` that are missing or failed; returns the results DataFrame."""

    from tqdm.auto import tqdm

    ids = [case_id(p, spec.notebook, spec.cells) for p in spec.cases]
    if len(set(ids)) != len(ids):
        raise SpecError(f"spec {spec.path.name}: the same case is listed more than once")
    spec.output.mkdir(parents=True, exist_ok=True)
    todo = [(p, cid) for p, cid in zip(spec.cases, ids)
            if (st := _load_status(spec.output / "cases" / cid)) is None or st["status"] != "ok"]
    n = workers or spec.workers or os.cpu_count() or 1
    log(f"{spec.notebook.name}: {len(spec.cases)} cases, {len(spec.cases) - len(todo)} done before, "
        f"{len(todo)} to run on {min(n, max(len(todo), 1))} workers -> {spec.output}")
    meta = provenance()
    stop, lock = threading.Event(), threading.Lock()
    procs = _CaseProcesses(spec.output / "workers.log")
    bar = tqdm(total=len(spec.cases), initial=len(spec.cases) - len(todo), unit="case", desc="sweep",
               disable=not progress)
    pool = ThreadPoolExecutor(max(1, n))
    try:
        futures = [pool.submit(_run_case, spec, p, cid, meta, stop, procs) for p, cid in todo]
        for fut in as_completed(futures):
            st = fut.result()
            with lock:
                _write_results(spec, ids)  # after every case: results.csv is always current
            bar.update(1)
            if st["status"] != "ok":
                bar.write(f"case {st['case_id']} {st['params']} failed: {st['error']}")
    except KeyboardInterrupt:
        stop.set()
        procs.terminate()
        for fut in futures:
            fut.cancel()
        raise
    finally:
        pool.shutdown(wait=True, cancel_futures=True)
        procs.close()
        bar.close()
        _write_results(spec, ids)
    return results_table(spec, ids)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m regen_suspension.workflow.papermill_sweep",
                                 description="run a chapter notebook over a grid of parameters (papermill)")
    ap.add_argument("spec", nargs="?", help="the sweep's YAML spec (see notebooks/sweeps/)")
    ap.add_argument("--workers", type=int, default=None, help="cases run at once (default: spec, else the cores)")
    ap.add_argument("--no-progress", action="store_true", help="no progress bar")
    args = ap.parse_args(argv)
    if not args.spec:
        ap.error("give a spec file, for example notebooks/sweeps/ch4_efficiency.yaml")
    if args.workers is not None and args.workers < 1:
        print(f"error: --workers {args.workers}: must be >= 1", file=sys.stderr)
        return 2
    try:
        spec = load_spec(args.spec)
        writable_dir(spec.output, f"spec {Path(args.spec).name}: output")
    except (SpecError, ParameterNameError, ParameterError, ValueError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    t0 = time.perf_counter()
    try:
        df = run_sweep(spec, args.workers, progress=not args.no_progress)
    except KeyboardInterrupt:
        print(f"\ninterrupted: finished cases are kept in {spec.output}; run the same command to go on",
              file=sys.stderr)
        return 130
    failed = df[df["status"] != "ok"]
    print(f"{len(df) - len(failed)} of {len(df)} cases ok in {time.perf_counter() - t0:.1f} s; "
          f"results: {spec.output / 'results.csv'}")
    if len(failed):
        print(f"{len(failed)} case(s) failed:", file=sys.stderr)
        for i, r in failed.iterrows():
            print(f"  {r['case_id']} {spec.cases[i]}: {r['status']}: {r['error']}", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
