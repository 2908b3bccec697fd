"""Batch runs of the chapter notebooks with papermill (``make run``).

``python -m regen_suspension.workflow.batch --out runs`` executes every chapter
notebook with its default parameters (or ``-p name value`` overrides) and
writes, under ``--out``:

* the executed notebooks and an HTML export of each (readable without a kernel);
* every figure, under ``figures/``, and every table the notebooks write, as CSV;
* ``thesis_comparison.csv`` (written by ``05_feasibility_summary``), whose table it prints.

Before any kernel starts, :func:`validate` checks every ``-p`` name against the
notebook's ``parameters`` cell and every value: its type against the default's,
its range by building the package's own parameter objects. A bad value stops
the run in about a second with one line naming the parameter, the value and
what is allowed.

The chapters are independent, so two run at once (``--workers``, default: the cores, at most
two), each in its own process and kernel, the longest first: about a third less wall time than one
after another on two cores (142 s against 206 s with warm caches, measured). With empty caches the
first two chapters start with the same quarter-car compile, and one of them waits for the other's
comparison studies: the waiting core compiles the later chapters' vehicle kernels meanwhile
(:func:`compile_ahead`) and computes the studies' road-shape sweeps (:func:`regen_suspension.thesis.studies`).
A cold ``make run`` from a fresh clone (``.venv`` made first): 215 s before those two, 165 s after.

Each notebook writes its figures and tables into a staging folder; only when
it finishes are they moved into place (replacing that notebook's previous set,
listed in ``figures/.<notebook>.json``). A notebook that fails leaves its
executed notebook and HTML (with the error) and no partial figures.

Plain ``papermill`` runs the notebooks too, but it only warns about a
misspelt parameter name and checks no value: this wrapper is the safe way.
"""
from __future__ import annotations

import argparse
import ast
import json
import multiprocessing
import os
import re
import shutil
import subprocess
import sys
import tempfile
import time
from concurrent.futures import ProcessPoolExecutor, as_completed
from pathlib import Path

import pandas as pd

from ..dampers import damper as damper_by_name
from ..dampers import fixed_re
from ..design import design_grid
from ..parameters import ParameterError, check_finite, check_positive, thesis_generator
from ..paths import check_formats, notebook_dir, runs_dir, writable_dir
from ..roads import city_road
from ..simulation import check_input_frequency
from ..thesis import format_table
from ..vehicles import vehicle_preset
from .ipc_kernel import IPCKernelManager

NOTEBOOK_DIR = notebook_dir()
CHAPTERS = ("02_regenerative_damper", "03_ride_and_tire_loads", "04_energy_regeneration", "05_feasibility_summary",
            "06_design_space", "07_vehicle_models")
CHECK_MARK = "# NBVAL_CHECK_OUTPUT"


class ParameterNameError(KeyError):
    """A parameter name that the notebook's parameters cell does not define."""

    def __str__(self):
        return str(self.args[0]) if self.args else ""


def notebook_parameters(path) -> dict:
    """Names and default values of the notebook's cell tagged ``parameters`` (literals only).

    Reads the notebook as plain JSON: importing nbformat alone takes about 2 s, and this check must
    answer before any of that.
    """
    with open(path, encoding="utf-8") as fh:
        nb = json.load(fh)
    for cell in nb["cells"]:
        if cell["cell_type"] == "code" and "parameters" in cell.get("metadata", {}).get("tags", []):
            src = cell["source"] if isinstance(cell["source"], str) else "".join(cell["source"])
            out = {}
            for node in ast.parse(src).body:
                if isinstance(node, ast.Assign) and len(node.targets) == 1 and isinstance(node.targets[0], ast.Name):
                    out[node.targets[0].id] = ast.literal_eval(node.value)
            return out
    raise ValueError(f"{path}: no cell tagged 'parameters'")


# ----------------------------------------------------------- validation


def _check_speed(v):

    s = check_positive("speed_kmh", v, "vehicle speed, km/h")
    check_input_frequency(city_road().max_input_frequency_hz(s / 3.6), f"speed_kmh = {s:g} on the stand-in roads")


def _check_formats(v):

    try:
        check_formats(v)
    except ValueError as exc:
        raise ParameterError(str(exc)) from None


def _range_checks() -> dict:
    """{parameter: check} - each builds the package's own objects, so the limits are the model's."""

    return {
        "speed_kmh": _check_speed,
        "re_ohm": lambda v: fixed_re(v),
        "flux_density_t": lambda v: thesis_generator(flux_density_t=v),
        "road_factor": lambda v: city_road().scaled(v),
        "seed": lambda v: city_road(seed=v),
        "stand_in": lambda v: city_road(stand_in=v),
        "damper": lambda v: damper_by_name(v, re_ohm=0.0),  # the name; fixed_re takes the notebook's re_ohm
        "figure_formats": _check_formats,
        "grid_size": lambda v: design_grid(v),
        "vehicle": lambda v: vehicle_preset(v),
        "seat_fraction": _check_seat_fraction,
    }


def _check_seat_fraction(v) -> None:

    if not 0.0 <= check_finite("seat_fraction", v, "seat position along the wheelbase, -") <= 1.0:
        raise ParameterError(f"seat_fraction = {v!r}: must be in [0, 1] (0 over the rear axle, 1 over the front axle)")


def _coerce(name: str, value, default):
    """``value`` with the type of ``default``; a ParameterError names the parameter otherwise."""

    kind = type(default)
    number = isinstance(value, (int, float)) and not isinstance(value, bool)
    if kind is bool:
        ok = isinstance(value, bool)
    elif kind is float:
        ok, value = number, (float(value) if number else value)
    elif kind is int:
        ok = number and float(value).is_integer()
        value = int(value) if ok else value
    else:
        ok = isinstance(value, kind)
    if not ok:
        raise ParameterError(f"{name} = {value!r}: must be {'a number' if kind in (int, float) else kind.__name__}"
                             f"{' (an integer)' if kind is int else ''}, like the default {default!r}")
    return value


def validate(notebook, parameters: dict) -> dict:
    """Check ``parameters`` for ``notebook`` before anything runs; return them with the defaults' types.

    Raises
    ------
    ParameterNameError
        A name the notebook's parameters cell does not define (the message lists those it does).
    ParameterError
        A value of the wrong type, or outside what the model allows (names the value and the limit).
    """
    known = notebook_parameters(notebook)
    unknown = sorted(set(parameters) - set(known))
    if unknown:
        raise ParameterNameError(f"{Path(notebook).stem}: unknown parameter(s) {unknown}; "
                                 f"the parameters cell defines {sorted(known)}")
    checks = _range_checks()
    out = {}
    for name, value in parameters.items():
        v = _coerce(name, value, known[name])
        if name in checks:
            checks[name](v)
        out[name] = v
    return out


# ------------------------------------------------------------ execution


def execute(notebook, output, parameters: dict | None = None, cwd=None, html: bool = True, moved=None):
    """Validate, then run ``notebook`` with papermill into ``output``; returns the executed path.

    The HTML export is written next to the executed notebook, also when a cell fails (papermill's
    error is re-raised after it). ``moved = (staging, final)``: the notebook wrote into the folder
    ``staging``, whose files will be moved to ``final``; every path the notebook shows is given
    as where the file will be.
    """
    import papermill as pm  # papermill, nbclient and nbconvert load in seconds: only where a notebook runs

    params = validate(notebook, dict(parameters or {}))
    out = Path(output)
    out.parent.mkdir(parents=True, exist_ok=True)
    try:
        pm.execute_notebook(str(notebook), str(out), parameters=params, kernel_name="python3",
                            cwd=str(cwd or Path(notebook).parent), progress_bar=False,
                            kernel_manager_class=IPCKernelManager)
    finally:
        if moved and out.is_file():
            out.write_text(out.read_text(encoding="utf-8").replace(str(moved[0]), str(moved[1])), encoding="utf-8")
        if html and out.is_file():
            export_html(out)
    return out


#: the lab template without its scripts from CDNs (see :func:`export_html`)
OFFLINE_TEMPLATE = """{%- extends 'index.html.j2' -%}
{%- block html_head_js_requirejs -%}{%- endblock html_head_js_requirejs -%}
{%- block html_head_js_mathjax -%}{%- endblock html_head_js_mathjax -%}
{%- block html_head_js_mermaidjs -%}{%- endblock html_head_js_mermaidjs -%}
"""


def export_html(executed) -> Path:
    """HTML export of an executed notebook, next to it.

    Self-contained: nothing is fetched from the network. The saved widget state is left out (with
    it the export would draw the slider panels with JavaScript from a CDN); every panel falls back
    to its static snapshot (an ``<img>`` with a line saying the sliders are live in JupyterLab). The
    lab template's require.js, MathJax and mermaid scripts, all loaded from CDNs, are left out too:
    the notebooks' markdown has no LaTeX (the figures' math is drawn by matplotlib).
    """
    import nbformat  # loads in about a second (jsonschema): not on the refusal path
    import jinja2
    from nbconvert import HTMLExporter

    nb = nbformat.read(str(executed), as_version=4)
    nb.metadata.pop("widgets", None)
    exporter = HTMLExporter(template_name="lab", template_file="offline.html.j2",
                            extra_loaders=[jinja2.DictLoader({"offline.html.j2": OFFLINE_TEMPLATE})])
    body, _ = exporter.from_notebook_node(nb)
    path = Path(executed).with_suffix(".html")
    path.write_text(body, encoding="utf-8")
    return path


def _manifest(out: Path, name: str) -> Path:
    return out / "figures" / f".{name}.json"


def publish(stage: Path, out: Path, name: str) -> list[str]:
    """Move a finished notebook's staged outputs into ``out``, replacing that notebook's previous set.

    Figures go to ``out/figures``, tables (CSV) to ``out``. The files of the previous run of the same
    notebook that this run did not write again are removed, so ``out`` holds one consistent set.
    """
    figs = out / "figures"
    figs.mkdir(parents=True, exist_ok=True)
    new = sorted(p.relative_to(stage).as_posix() for p in stage.rglob("*") if p.is_file())
    man = _manifest(out, name)
    old = json.loads(man.read_text()) if man.is_file() else []
    for rel in set(old) - set(new):
        (out / rel).unlink(missing_ok=True)
    for rel in new:
        dest = out / rel
        dest.parent.mkdir(parents=True, exist_ok=True)
        os.replace(stage / rel, dest)
    man.write_text(json.dumps(new, indent=0))
    shutil.rmtree(stage, ignore_errors=True)
    return new


def run_chapter(name: str, out: Path, params: dict) -> tuple[bool, str]:
    """Run one chapter notebook into ``out`` through a staging folder; (ok, message)."""
    stage = out / ".staging" / name
    shutil.rmtree(stage, ignore_errors=True)
    stage.mkdir(parents=True)
    t = time.perf_counter()
    try:
        execute(NOTEBOOK_DIR / f"{name}.ipynb", out / f"{name}.ipynb", {**params, "out_dir": str(stage)},
                moved=(stage, out))
    except Exception as exc:  # the executed notebook and its HTML keep the traceback; no partial figures
        shutil.rmtree(stage, ignore_errors=True)
        first = str(exc).strip().splitlines()
        why = next((ln for ln in reversed(first) if ln.strip()), type(exc).__name__)
        return False, f"{name}: FAILED after {time.perf_counter() - t:.1f} s: {why} (see {out / name}.html)"
    files = publish(stage, out, name)
    n_fig = sum(1 for f in files if f.startswith("figures/") and f.endswith(".png"))
    return True, f"{name}: {time.perf_counter() - t:.1f} s, {n_fig} figures -> {out / name}.ipynb, .html"


MAX_WORKERS = 2  # the notebooks' own sweeps use the cores too: more kernels at once only compete
#: the order the chapters start in: the longest first (measured: 02 with the first compile, 03, 07, 06)
START_ORDER = ("02_regenerative_damper", "03_ride_and_tire_loads", "07_vehicle_models", "06_design_space",
               "04_energy_regeneration", "05_feasibility_summary")


#: what a chapter compiles that the others do not: its models' kernels, compiled ahead (:func:`compile_ahead`)
AHEAD = {"07_vehicle_models": ("full", "half"), "06_design_space": ("stream",)}


def compile_ahead(kinds) -> None:
    """Compile (or load) the kernels of the vehicle models ``kinds`` and their metrics: a short city run of each.

    ``"stream"`` is what the design space's grid sweep and every speed sweep add to the quarter car's: the
    reduction of its records while they integrate (:func:`regen_suspension.road_pass.absorb`,
    :mod:`regen_suspension.streamed`). The first chapters' speed sweeps need it too, and whichever process comes
    to it first compiles it under its lock.

    The batch runs this in a process of its own beside the first chapters. Those two start with the same
    quarter-car compile, which one of them does under its lock while the other waits; the idle core
    compiles the half and full car meanwhile, so the chapter that needs them later loads them (the
    keyed folder is shared, :mod:`regen_suspension.jit_cache`). Nothing it computes is kept but the
    compiled code.
    """
    from ..dampers import regenerative
    from ..simulation import simulate
    from ..vehicles import thesis_car

    from ..simulation import prepare_case
    from ..streamed import run_metrics

    for kind in kinds:
        if kind == "stream":
            run_metrics([prepare_case(city_road(length_m=200.0), regenerative(), 50.0, 3.0)])
        else:
            simulate(city_road(length_m=200.0), regenerative(), 50.0, 3.0, vehicle=thesis_car(kind)).metrics()


def ahead_kinds(names) -> tuple:
    """The vehicle models whose kernels the chapters ``names`` compile and the first ones do not (:data:`AHEAD`)."""
    return tuple(dict.fromkeys(k for nm in names for k in AHEAD.get(nm, ())))


def _ahead(names) -> multiprocessing.Process | None:
    """The :func:`compile_ahead` process for the chapters ``names`` (started), or None if none asks for one."""
    kinds = ahead_kinds(names)
    if not kinds:
        return None
    proc = multiprocessing.get_context("spawn").Process(target=compile_ahead, args=(kinds,), daemon=True)
    proc.start()
    return proc


def run_chapters(names, out: Path, params: dict, workers: int | None = None) -> list[tuple[str, bool]]:
    """Run chapter notebooks ``names``, ``workers`` at once (each in its own process and kernel).

    The chapters are independent: each writes through its own staging folder (:func:`run_chapter`).
    Prints each one's line as it finishes; returns ``(name, ok)`` in the order of ``names``.
    """

    n = min(len(names), workers or min(MAX_WORKERS, os.cpu_count() or 1))
    done = {}

    def record(name, ok, msg):
        print(msg, flush=True)
        done[name] = ok

    if n <= 1:
        for name in names:
            record(name, *run_chapter(name, out, params))
        return [(name, done[name]) for name in names]
    order = sorted(names, key=lambda nm: START_ORDER.index(nm) if nm in START_ORDER else len(START_ORDER))
    ahead = _ahead(order[n:])  # the chapters that start later; a failure there only leaves their own compile to them
    with ProcessPoolExecutor(n, mp_context=multiprocessing.get_context("spawn")) as pool:
        futures = {pool.submit(run_chapter, name, out, params): name for name in order}
        for f in as_completed(futures):
            try:
                ok, msg = f.result()
            except Exception as exc:  # the worker process itself died: the other chapters still finish
                ok, msg = False, f"{futures[f]}: FAILED: {type(exc).__name__}: {exc}"
            record(futures[f], ok, msg)
    if ahead is not None:
        ahead.join()
    return [(name, done[name]) for name in names]


# ------------------------------------------------- what a parameter changes


def _signature(cell, out_dir: str) -> list:
    """The outputs of an executed cell, with what differs between identical runs taken out.

    Removed: widget model ids, object addresses, pandas Styler ids and the run's own output folder. The
    stream outputs of a name are merged into one, at its first place, as nbval stores them: how many
    messages the kernel splits a cell's printing into depends on timing (its output thread flushes
    every few ms), not on what it printed, and nbclient keeps one output per message.
    """

    def clean(data):
        text = data if isinstance(data, str) else "".join(data) if isinstance(data, list) else json.dumps(data)
        text = re.sub(r" at 0x[0-9a-f]+", " at 0x", text)
        text = re.sub(r"T_[0-9a-f]{5}", "T_", text)
        return text.replace(str(out_dir), "<out_dir>")

    sig, streams = [], {}  # streams: name -> its place in sig and its text so far
    for o in cell.get("outputs", []):
        if o.get("output_type") == "stream":
            name, text = o.get("name"), o.get("text", "")
            text = text if isinstance(text, str) else "".join(text)
            if name in streams:
                streams[name][1] += text
            else:
                streams[name] = [len(sig), text]
                sig.append(None)  # filled below, once every piece of this stream is in
        elif o.get("output_type") == "error":
            sig.append(("error", o.get("ename"), clean(o.get("evalue", ""))))
        else:
            sig += [(mime, clean(data)) for mime, data in sorted(o.get("data", {}).items())
                    if mime != "application/vnd.jupyter.widget-view+json"]
    for name, (place, text) in streams.items():
        sig[place] = ("stream", name, clean(text))
    return sig


def first_effect(notebook, name: str, value, baseline, out_dir, baseline_out_dir) -> str | None:
    """The first output of ``notebook`` that setting parameter ``name`` to ``value`` changes.

    Runs the notebook cell by cell (parameters injected as papermill does, ``out_dir`` set to
    ``out_dir``) and compares each cell's outputs with the executed ``baseline`` notebook (run with
    the default parameters and ``out_dir = baseline_out_dir``); papermill's injected-parameters
    cells are run but not compared, so a baseline with or without one serves. Stops at the first
    difference, or at the first figure file of a format the defaults do not write. Returns a
    one-line description naming the cell by its index in ``notebook``, or None when no output
    changed: then the parameter does nothing in this notebook.
    """
    import nbformat  # loads in about a second (jsonschema): not on the refusal path
    from nbclient import NotebookClient
    from papermill.execute import prepare_notebook_metadata
    from papermill.iorw import load_notebook_node
    from papermill.parameterize import parameterize_notebook

    def injected(cell):
        return "injected-parameters" in cell.metadata.get("tags", [])

    params = validate(notebook, {name: value, "out_dir": str(out_dir)})
    base = [c for c in nbformat.read(str(baseline), as_version=4).cells if not injected(c)]
    src = load_notebook_node(str(notebook))  # as papermill reads it (every cell gets a tag list)
    nb = parameterize_notebook(src, params, kernel_name="python3")
    prepare_notebook_metadata(nb, str(notebook), str(Path(out_dir) / Path(notebook).name))
    if sum(not injected(c) for c in nb.cells) != len(base):
        raise ValueError(f"{baseline}: {len(base)} cells, but {notebook} has {sum(not injected(c) for c in nb.cells)}")
    fig_dir = Path(out_dir) / "figures"
    defaults = notebook_parameters(notebook)  # the baseline ran with the notebook's default formats
    base_ext = {f".{f}" for f in check_formats(defaults.get("figure_formats", "png"))}
    client = NotebookClient(nb, kernel_name="python3", timeout=600, allow_errors=True,
                            kernel_manager_class=IPCKernelManager,
                            resources={"metadata": {"path": str(Path(notebook).parent)}})
    refs = iter(enumerate(base))
    with client.setup_kernel():
        for i, cell in enumerate(nb.cells):
            if injected(cell):
                client.execute_cell(cell, i)
                continue
            k, ref = next(refs)
            if cell.cell_type != "code":
                continue
            client.execute_cell(cell, i)
            if _signature(cell, out_dir) != _signature(ref, baseline_out_dir):
                return f"cell {k} ({cell.source.splitlines()[0][:60]!r}) changes"
            new_ext = {p.suffix for p in fig_dir.glob("*")} - base_ext if fig_dir.is_dir() else set()
            if new_ext:
                return f"cell {k} writes {', '.join(sorted(new_ext))} figures"
    return None


# ----------------------------------------------------- committed notebooks


def committed_state_problems(notebook) -> list[str]:
    """What a committed notebook holds beyond its stored checked outputs (empty: it is clean)."""
    import nbformat  # loads in about a second (jsonschema): not on the refusal path

    nb = nbformat.read(str(notebook), as_version=4)
    problems = []
    if "widgets" in nb.metadata:
        problems.append("widget state in the notebook metadata")
    for i, cell in enumerate(nb.cells):
        if cell.cell_type != "code":
            continue
        checked = cell.source.startswith(CHECK_MARK)
        for o in cell.get("outputs", []):
            if not (checked and o.get("output_type") == "stream" and o.get("name") == "stdout"):
                problems.append(f"cell {i}: a {o.get('output_type')} output"
                                f"{'' if checked else ' in a cell that nbval does not check'}")
        if not checked and cell.get("execution_count") is not None:
            problems.append(f"cell {i}: an execution count in a cell that nbval does not check")
    return problems


def _committed(notebook, reference=None):
    """The committed notebook: ``reference``, else git HEAD's ``notebook``; None where there is none."""
    import nbformat  # loads in about a second (jsonschema): not on the refusal path

    if reference is not None:
        text = Path(reference).read_text(encoding="utf-8")
    else:
        path = Path(notebook).resolve()
        try:
            rel = path.relative_to(NOTEBOOK_DIR.parent)
            text = subprocess.run(["git", "-C", str(NOTEBOOK_DIR.parent), "show", f"HEAD:{rel.as_posix()}"],
                                  capture_output=True, text=True, check=True).stdout
        except (ValueError, OSError, subprocess.CalledProcessError):
            return None
    return nbformat.reads(text, as_version=4)


def strip(notebook, reference=None) -> int:
    """Restore a notebook's committed state: no outputs but the checked cells' stored ones.

    Keeps every edit to the sources. The notebook's metadata (JupyterLab rewrites ``language_info``
    and adds widget state) and the id of every cell whose source is unchanged come back from the
    committed notebook (in git HEAD, or the ``reference`` notebook file); a checked cell whose source
    matches gets the committed outputs back; an edited checked cell is emptied (``--refresh-checked``
    re-creates it). Returns the number of checked cells restored.
    """
    import nbformat  # loads in about a second (jsonschema): not on the refusal path

    committed = _committed(notebook, reference)
    nb = nbformat.read(str(notebook), as_version=4)
    nb.metadata.pop("widgets", None)
    ids, stored = {}, {}
    if committed is not None:
        nb.metadata = committed.metadata
        for c in committed.cells:
            ids.setdefault((c.cell_type, c.source), c.get("id"))
            if c.cell_type == "code" and c.source.startswith(CHECK_MARK):
                stored[c.source] = (c.outputs, c.execution_count)
    n = 0
    for cell in nb.cells:
        if ids.get((cell.cell_type, cell.source)):
            cell.id = ids[(cell.cell_type, cell.source)]
        if cell.cell_type != "code":
            continue
        cell.outputs, cell.execution_count = [], None
        if cell.source in stored:
            cell.outputs, cell.execution_count = stored[cell.source]
            n += 1
    nbformat.write(nb, str(notebook))
    return n


def refresh_checked_outputs(notebook) -> int:
    """Execute ``notebook`` and store back only the text outputs of its checked cells.

    nbval (``--nbval-lax``) compares the cells marked ``# NBVAL_CHECK_OUTPUT``
    against their stored outputs; every other output (figures, tables,
    widgets) is stripped, so git holds no executed results. Returns the number
    of checked cells.
    """
    import nbformat  # loads in about a second (jsonschema): not on the refusal path

    src = Path(notebook)
    with tempfile.TemporaryDirectory() as d:
        ran = execute(src, Path(d) / src.name, {"out_dir": d}, html=False)
        executed = nbformat.read(str(ran), as_version=4)
    nb = nbformat.read(str(src), as_version=4)
    nb.metadata.pop("widgets", None)
    n = 0
    done_cells = [c for c in executed.cells if "injected-parameters" not in c.metadata.get("tags", [])]
    if len(done_cells) != len(nb.cells):
        raise RuntimeError(f"{src}: executed notebook has {len(done_cells)} cells, source {len(nb.cells)}")
    for cell, done in zip(nb.cells, done_cells):
        if cell.cell_type != "code":
            continue
        cell.execution_count = None
        cell.outputs = []
        if cell.source.startswith(CHECK_MARK):
            cell.outputs = [o for o in done.outputs if o.get("output_type") == "stream" and o.get("name") == "stdout"]
            cell.execution_count = done.execution_count  # nbval treats stored outputs without one as unrun
            n += 1
    nbformat.write(nb, str(src))
    return n


# ------------------------------------------------------------------ CLI


def _value(text: str):
    try:
        return ast.literal_eval(text)
    except (ValueError, SyntaxError):
        return text


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description="run the chapter notebooks with papermill")
    ap.add_argument("--out", default=None, help="output folder (default: the repository's runs/)")
    ap.add_argument("-p", "--parameter", nargs=2, action="append", default=[], metavar=("NAME", "VALUE"))
    ap.add_argument("--only", nargs="*", help="chapter notebooks to run (default: all)")
    ap.add_argument("--workers", type=int, default=None,
                    help=f"notebooks run at once, each in its own kernel (default: the cores, at most {MAX_WORKERS})")
    ap.add_argument("--refresh-checked", action="store_true",
                    help="re-execute the notebooks and store only the outputs of the nbval-checked cells")
    ap.add_argument("--strip", action="store_true",
                    help="restore the committed state of the notebooks (outputs a JupyterLab session saved are removed)")
    args = ap.parse_args(argv)
    names = args.only or list(CHAPTERS)
    bad = sorted(set(names) - set(CHAPTERS))
    if bad:
        print(f"error: --only {bad}: the chapter notebooks are {list(CHAPTERS)}", file=sys.stderr)
        return 2
    if args.strip:
        for name in names:
            print(f"{name}: committed state restored ({strip(NOTEBOOK_DIR / f'{name}.ipynb')} checked cells kept)")
        return 0
    if args.refresh_checked:
        for name in names:
            print(f"{name}: {refresh_checked_outputs(NOTEBOOK_DIR / f'{name}.ipynb')} checked cells stored")
        return 0

    out = Path(args.out).resolve() if args.out else runs_dir()
    params = {k: _value(v) for k, v in args.parameter}
    if "out_dir" in params:
        print("error: out_dir is set by the runner; use --out", file=sys.stderr)
        return 2
    try:  # every notebook's parameters, before any kernel starts
        for name in names:
            validate(NOTEBOOK_DIR / f"{name}.ipynb", params)
    except (ParameterNameError, ParameterError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    if args.workers is not None and args.workers < 1:
        print(f"error: --workers {args.workers}: must be >= 1", file=sys.stderr)
        return 2
    try:
        writable_dir(out, "--out")
    except ValueError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    t0 = time.perf_counter()
    failed = [name for name, ok in run_chapters(names, out, params, args.workers) if not ok]
    shutil.rmtree(out / ".staging", ignore_errors=True)
    table = out / "thesis_comparison.csv"
    if "05_feasibility_summary" in names and table.is_file() and "05_feasibility_summary" not in failed:


        print("\nThesis vs workbook at the thesis's parameters (relative difference = workbook / thesis - 1)")
        print(format_table(pd.read_csv(table, index_col=0)))
    n = len(list((out / "figures").glob("*.png")))
    print(f"\n{n} figures in {out / 'figures'}; total {time.perf_counter() - t0:.1f} s")
    if failed:
        print(f"{len(failed)} notebook(s) failed: {', '.join(failed)}", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
