"""The main job as a reader meets it: ``make run``'s outputs, and what every notebook parameter does.

The chapter notebooks run in full once per session, under nbval (``tests/conftest.py`` keeps that
run as ``make run`` writes it); run alone, this module makes one batch run instead. Its tests:

* every HTML export shows every figure its notebook saved, plus a static snapshot per slider panel,
  fetches nothing from the network and names no staging folder;
* the figures are 150 dpi PNGs, one set (no stale or duplicate figures), and every table lands;
* each parameter of each notebook changes what it must, in the direction physics says
  (:data:`EFFECTS`, on the headline numbers, all variants of a notebook in one kernel), and a
  rerun with the defaults changes nothing; the parameters that act after the headline cell
  (:data:`LATE`) change first a cell that uses them (:func:`regen_suspension.workflow.batch.first_effect`).
"""
import concurrent.futures as cf
import copy
import json
import multiprocessing
import re
from pathlib import Path

import nbformat
import pytest

from regen_suspension.workflow import batch

COMPARED = ("02_regenerative_damper", "03_ride_and_tire_loads", "04_energy_regeneration", "05_feasibility_summary")
TABLES = {"02_regenerative_damper": {"generator_report.csv", "inductance_study.csv", "inductance_road_effect.csv"},
          "03_ride_and_tire_loads": {"ride_speed_sweep.csv", "ride_at_speed.csv", "sine_sweep_conventional.csv"},
          "04_energy_regeneration": {"energy_speed_sweep.csv", "policy_comparison.csv", "fixed_re_harvest.csv"},
          "05_feasibility_summary": {"thesis_comparison.csv", "feasibility_claims.csv"},
          "06_design_space": {"design_space_small.csv", "design_space_summary_small.csv",
                              "design_space_seed_ensemble.csv"},
          "07_vehicle_models": {"vehicle_presets.csv", "vehicle_modes.csv", "full_vs_quarter.csv",
                                "laws_comfort_full_vs_quarter.csv", "mass_effect.csv"}}


@pytest.fixture(scope="module")
def made(tmp_path_factory):
    from conftest import chapter_outputs

    kept = chapter_outputs(batch.CHAPTERS)  # nbval's run of this session
    if kept is not None:
        return kept
    out = tmp_path_factory.mktemp("runs")
    rc = batch.main(["--out", str(out)])
    assert rc == 0
    return out


def _published(out: Path, name: str) -> list[str]:
    return json.loads((out / "figures" / f".{name}.json").read_text())


@pytest.mark.parametrize("name", batch.CHAPTERS)
def test_html_shows_every_figure_and_a_snapshot_of_every_panel(made, name):
    html = (made / f"{name}.html").read_text(encoding="utf-8")
    pngs = [f for f in _published(made, name) if f.startswith("figures/") and f.endswith(".png")]
    snapshots = html.count("regen-panel-snapshot")
    assert snapshots >= 1, "each chapter has a slider panel, shown as a snapshot"
    assert "The sliders are live in JupyterLab" in html
    panel_images = html.count('alt="panel snapshot"') + html.count("alt='panel snapshot'")
    assert panel_images >= 2 * snapshots
    assert html.count("<img") == len(pngs) + panel_images, "one inline image per saved figure, the panels' snapshots"
    assert "Error displaying widget" not in html and "Traceback" not in html
    # self-contained, and every path it shows is where the file is, not the staging folder
    assert not re.findall(r"""<(?:script|link)[^>]+(?:src|href)=["']https?://""", html), "fetches from the network"
    assert ".staging" not in html
    # the comparison table says where it stands: at the thesis's parameters, whatever the notebook's
    text = html.replace("&#x27;", "'").replace("&#39;", "'")
    if name in COMPARED:
        assert "always at the thesis's own parameters" in text
    else:  # beyond the thesis: no comparison table, so none without its caption
        assert "thesis_value" not in text


@pytest.mark.parametrize("name", batch.CHAPTERS)
def test_figures_are_one_set_at_150_dpi_and_tables_land(made, name):
    from PIL import Image

    files = _published(made, name)
    for f in files:
        assert (made / f).is_file(), f
    pngs = [made / f for f in files if f.endswith(".png")]
    assert pngs
    for p in pngs:
        dpi = Image.open(p).info["dpi"]
        assert min(dpi) >= 149.9, (p.name, dpi)  # stored as pixels per metre: 150 dpi reads back as 149.999
    assert TABLES[name] <= {f for f in files if f.endswith(".csv")}
    # no staging left, and every figure in figures/ belongs to exactly one notebook's set
    assert not (made / ".staging").exists()
    owners = [f for n in batch.CHAPTERS for f in _published(made, n) if f.startswith("figures/")]
    assert len(owners) == len(set(owners))
    assert {p.name for p in (made / "figures").iterdir() if not p.name.startswith(".")} == \
        {Path(f).name for f in owners}


def test_thesis_table_and_policy_and_inductance_tables_come_from_the_notebooks(made):
    import pandas as pd

    from regen_suspension import thesis

    tab = pd.read_csv(made / "thesis_comparison.csv", index_col=0)
    assert list(tab.index) == list(thesis.thesis_values().index)
    pol = pd.read_csv(made / "policy_comparison.csv", index_col=[0, 1])
    assert {"charging_fraction_voltage_switched", "charging_fraction_feasible"} <= set(pol.columns)
    ind = pd.read_csv(made / "inductance_study.csv", index_col=[0, 1])
    assert {"tau_charging_max_ms", "tau_shunt_compression_max_ms", "tau_shunt_rebound_max_ms"} <= set(ind.columns)


def _effect(args):
    return batch.first_effect(*args)


def _grows(key, low):
    return lambda d, v: v[key] / d[key] - 1.0 > low


def _ratio(key, low, high):
    return lambda d, v: low < v[key] / d[key] < high


def _moves(key, low, high=float("inf")):
    return lambda d, v: low < abs(v[key] / d[key] - 1.0) < high


HARVEST = {"07_vehicle_models": "city_total_energy_wh_per_km"}  # the others: city_mean_pob_w

#: parameter -> (value, what must happen to the headline numbers, check(defaults, variant)); a
#: (parameter, notebook) key overrides it for one notebook
EFFECTS = {
    "speed_kmh": (70.0, "the city RMS acceleration rises by more than 5 %: the road's velocity input grows "
                        "with speed (thesis Fig. 3.x: 0.35 m/s^2 at 10 km/h, 1.45 at 80)", _grows("city_rms_acc_mps2", 0.05)),
    "road_factor": (2.0, "twice the PSD: sqrt(2) = 1.41 times the RMS acceleration for a linear system; the "
                         "dampers' nonlinear laws may bend it, but not out of 1.2-1.6", _ratio("city_rms_acc_mps2", 1.2, 1.6)),
    "flux_density_t": (1.1, "k ~ B: the battery's power moves by more than 1 %", None),
    ("flux_density_t", "02_regenerative_damper"): (1.1, "the charging threshold E_ch/k grows as 1/B: x 1.37/1.1",
                                                   lambda d, v: abs(v["charging_threshold_mps"] / d["charging_threshold_mps"]
                                                                    - 1.37 / 1.1) < 1e-12),
    # over the road's 1000 m at 50 km/h the quarter car's RMS scatters by 0.8 % over 9 seeds (std, measured)
    "seed": (7, "another realisation of the same PSD: the city RMS acceleration moves, by less than 5 %",
             _moves("city_rms_acc_mps2", 1e-4, 0.05)),
    # 07's headline runs are 30 s long (not the road's 1000 m): over 9 seeds its seat RMS scatters by
    # 3.4 % (std, measured), a difference of two seeds by 4.8 %; 15 % is three of those
    ("seed", "07_vehicle_models"): (7, "another realisation of the same PSD: the seat's RMS acceleration moves, "
                                       "by less than 15 %", _moves("city_rms_acc_mps2", 1e-4, 0.15)),
    "stand_in": ("single_slope", "another road: the city RMS acceleration moves by more than 1 %",
                 _moves("city_rms_acc_mps2", 0.01)),
    "damper": ("continuous_symmetric", "another damper: its name and the city DLC change",
               lambda d, v: v["damper"] != d["damper"] and abs(v[_dlc(v)] / d[_dlc(d)] - 1.0) > 0.005),
    "vehicle": ("city_bus", "the bus (10 t, 8 generators per wheel) harvests several times the car",
                _ratio("city_total_energy_wh_per_km", 2.0, float("inf"))),
    "seat_fraction": (0.3, "the seat moves: its Wk changes, the harvest not by a bit (the seat does not act on the car)",
                      lambda d, v: abs(v["city_seat_wk_rms_mps2"] / d["city_seat_wk_rms_mps2"] - 1.0) > 0.005
                      and v["city_total_energy_wh_per_km"] == d["city_total_energy_wh_per_km"]),
    ("re_ohm", "06_design_space"): (120.0, "the fixed-Re design's harvest moves by more than 1 %",
                                    _moves("city_mean_pob_w", 0.01)),
    "figure_formats": ("png,svg", "the notebook's figure set writes SVG as well", None),
}
#: parameters that act after the headline cell: the first cell they change must use them
LATE = {("re_ohm", n): 120.0 for n in ("02_regenerative_damper", "03_ride_and_tire_loads", "04_energy_regeneration",
                                       "05_feasibility_summary", "07_vehicle_models")} | {("grid_size", "06_design_space"): "full"}


def _dlc(h):
    return "city_max_dlc" if "city_max_dlc" in h else "city_dlc"


def _effect_of(name, param):
    value, why, check = EFFECTS.get((param, name), EFFECTS.get(param, (None, None, None)))
    if param == "flux_density_t" and check is None:
        check = _moves(HARVEST.get(name, "city_mean_pob_w"), 0.01)
    if param == "figure_formats":
        check = lambda d, v: d["_formats"] == ["png"] and v["_formats"] == ["png", "svg"]  # noqa: E731
    return value, why, check


def _headline_runs(args):
    """{label: headline numbers} of one notebook for each set of parameters, all in one kernel.

    Each run executes the parameters cell with the changes applied (as papermill injects them),
    then every cell up to the one tagged ``metrics``, which writes the headline numbers to
    ``metrics_path``; a probe then reads the notebook's figure formats and output folder.
    """
    import nbformat
    from nbclient import NotebookClient

    name, variants, folder = args
    nb = nbformat.read(str(batch.NOTEBOOK_DIR / f"{name}.ipynb"), as_version=4)
    tags = [c.metadata.get("tags", []) for c in nb.cells]
    first = next(i for i, t in enumerate(tags) if "parameters" in t)
    last = next(i for i, t in enumerate(tags) if "metrics" in t)
    out = {}
    # nbclient writes each executed cell into its notebook at the index given: a copy of its own
    client = NotebookClient(copy.deepcopy(nb), kernel_name="python3", timeout=600,
                            kernel_manager_class=batch.IPCKernelManager,
                            resources={"metadata": {"path": str(batch.NOTEBOOK_DIR)}})
    with client.setup_kernel():
        for label, changes in variants.items():
            d = Path(folder) / label
            values = {"out_dir": str(d), "metrics_path": str(d / "metrics.json"), **changes}
            batch.validate(batch.NOTEBOOK_DIR / f"{name}.ipynb", values)
            cells = [nbformat.v4.new_code_cell(nb.cells[first].source + "\n" +
                                               "\n".join(f"{k} = {v!r}" for k, v in values.items()))]
            cells += [copy.deepcopy(c) for c in nb.cells[first + 1:last + 1] if c.cell_type == "code"]
            cells.append(nbformat.v4.new_code_cell("import json as _j\nprint(_j.dumps({'_formats': list(figs.formats), "
                                                   "'_out': str(OUT)}))"))
            for i, cell in enumerate(cells):
                client.execute_cell(cell, i)
            # the probe's own line on stdout (a cold run may add stderr streams, e.g. from a first compile)
            text = "".join(o.get("text", "") for o in cells[-1].outputs if o.get("name") == "stdout")
            lines = [ln for ln in text.splitlines() if ln.startswith("{")]
            assert lines, f"{name}, {label}: the probe printed no line; its outputs: {cells[-1].outputs}"
            probe = json.loads(lines[-1])
            out[label] = json.loads((d / "metrics.json").read_text()) | probe
    return name, out


def _plan(made, tmp_path):
    """``(runs, late)``: each notebook's headline variants (:func:`_headline_runs`' arguments) and the late
    parameters' :func:`batch.first_effect` arguments (their baselines in ``made``, None: not needed)."""
    runs, late = {}, {}
    for name in batch.CHAPTERS:
        params = set(batch.notebook_parameters(batch.NOTEBOOK_DIR / f"{name}.ipynb"))
        # out_dir and metrics_path: every run below sets both and reads what they name
        todo = params - {"out_dir", "metrics_path"}
        variants = {"defaults": {}, "defaults again": {}}
        for p in sorted(todo):
            if (p, name) in LATE:
                late[(name, p)] = (batch.NOTEBOOK_DIR / f"{name}.ipynb", p, LATE[(p, name)],
                                   made and made / f"{name}.ipynb", tmp_path / "late" / name / p, made)
                continue
            value, why, check = _effect_of(name, p)
            assert check is not None, f"{name}: parameter {p} has no stated effect"
            variants[p] = {p: value}
        runs[name] = (name, variants, tmp_path / name)
    return runs, late


def test_every_parameter_does_what_it_must_in_its_notebook(tmp_path):
    # the headline runs start from the notebooks' sources, not from nbval's run (no ``made``): this test is not in
    # the chapters' group, so make test's other worker takes it while the first runs the notebooks
    runs, _late = _plan(None, tmp_path)
    ctx = multiprocessing.get_context("spawn")
    with cf.ProcessPoolExecutor(max_workers=2, mp_context=ctx) as pool:  # one kernel per core
        heads = dict(pool.map(_headline_runs, runs.values(), chunksize=1))
    failures = []
    for name, h in heads.items():
        assert all(Path(v["_out"]).name == label for label, v in h.items()), "out_dir: the notebook writes where it is told"
        d = {k: v for k, v in h.pop("defaults").items() if k != "_out"}
        again = {k: v for k, v in h.pop("defaults again").items() if k != "_out"}
        assert again == d, f"{name}: a rerun with the defaults changed a headline number"
        for p, v in h.items():
            value, why, check = _effect_of(name, p)
            if not check(d, v):
                failures.append(f"{name}: {p} = {value!r} should do this: {why}; defaults {d}, with it {v}")
    assert not failures, "\n".join(failures)


def test_every_late_parameter_first_changes_a_cell_that_uses_it(made, tmp_path):
    _runs, late = _plan(made, tmp_path)
    assert {p for _n, p in late} == {p for p, _n in LATE}
    ctx = multiprocessing.get_context("spawn")
    with cf.ProcessPoolExecutor(max_workers=2, mp_context=ctx) as pool:  # one kernel per core
        late_done = {k: pool.submit(_effect, v) for k, v in late.items()}
        late_done = {k: f.result() for k, f in late_done.items()}
    failures = []
    for (name, p), msg in late_done.items():
        nb = nbformat.read(str(batch.NOTEBOOK_DIR / f"{name}.ipynb"), as_version=4)
        cell = int(re.match(r"cell (\d+) ", msg or "cell -1 ").group(1)) if msg else None
        if cell is None or p not in nb.cells[cell].source:
            failures.append(f"{name}: {p} should first change a cell that uses it; got {msg!r}")
    assert not failures, "\n".join(failures)
