"""The papermill wrapper, the committed notebooks and the slider panels (without a browser)."""
import shutil
import subprocess
import sys
from pathlib import Path

import nbformat
import numpy as np
import pytest

from regen_suspension.workflow import batch
from regen_suspension import widgets as RW

NB = Path(__file__).resolve().parents[1] / "notebooks"
EXPECTED = {"speed_kmh", "re_ohm", "flux_density_t", "road_factor", "seed", "stand_in", "out_dir", "figure_formats",
            "metrics_path"}
EXTRA = {"04_energy_regeneration": {"damper"},  # the damper of its headline numbers
         "06_design_space": {"grid_size"},
         "07_vehicle_models": {"vehicle", "damper", "seat_fraction"}}


@pytest.mark.parametrize("name", batch.CHAPTERS)
def test_every_chapter_has_the_parameters_cell(name):
    params = batch.notebook_parameters(NB / f"{name}.ipynb")
    assert set(params) == EXPECTED | EXTRA.get(name, set())
    assert isinstance(params["speed_kmh"], float) and params["out_dir"] == ""


def test_papermill_reads_every_parameter_line():
    # papermill parses the parameters cell itself (for `papermill --help-notebook`); a quote in a
    # comment made it drop a line with a warning
    from papermill.inspection import _infer_parameters
    from papermill.iorw import load_notebook_node

    for name in batch.CHAPTERS:
        found = {p.name for p in _infer_parameters(load_notebook_node(str(NB / f"{name}.ipynb")))}
        assert found == EXPECTED | EXTRA.get(name, set()), name


def test_misspelt_parameter_is_an_error(tmp_path):
    with pytest.raises(batch.ParameterNameError, match=r"unknown parameter\(s\) \['speed_kph'\]"):
        batch.execute(NB / "04_energy_regeneration.ipynb", tmp_path / "out.ipynb", {"speed_kph": 60})
    assert not (tmp_path / "out.ipynb").exists()


BAD_VALUES = [
    ("speed_kmh", "-5", ["speed_kmh", "-5", "> 0"]),
    ("speed_kmh", "fast", ["speed_kmh", "'fast'", "number"]),
    ("speed_kmh", "400", ["400", "max_input_hz"]),
    ("seed", "2.5", ["seed", "2.5", "integer"]),
    ("flux_density_t", "0", ["flux_density_t", "0", "> 0"]),
    ("road_factor", "-1", ["road_factor", "-1", "> 0"]),
    ("re_ohm", "-3", ["re_ohm", "-3", ">= 0"]),
    ("figure_formats", "png,jpg", ["figure_formats", "jpg", "png, svg, pdf"]),
    ("stand_in", "measured", ["stand_in", "'measured'", "two_slope", "single_slope"]),
]


@pytest.mark.parametrize("name, value, words", BAD_VALUES, ids=[f"{n}={v}" for n, v, _ in BAD_VALUES])
def test_bad_value_fails_in_one_line_before_any_kernel(tmp_path, name, value, words):
    proc = subprocess.run([sys.executable, "-m", "regen_suspension.workflow.batch", "--out", str(tmp_path), "-p", name, value],
                          capture_output=True, text=True, timeout=120)
    assert proc.returncode == 2
    lines = [ln for ln in proc.stderr.splitlines() if ln.strip()]
    assert len(lines) == 1 and lines[0].startswith("error: "), proc.stderr
    for w in words:
        assert w in lines[0], (w, lines[0])
    assert not any(tmp_path.iterdir()), "nothing may be written before the values are checked"


def test_bad_worker_count_fails_in_one_line_before_any_kernel(tmp_path):
    proc = subprocess.run([sys.executable, "-m", "regen_suspension.workflow.batch", "--out", str(tmp_path), "--workers", "0"],
                          capture_output=True, text=True, timeout=120)
    assert proc.returncode == 2
    lines = [ln for ln in proc.stderr.splitlines() if ln.strip()]
    assert lines == ["error: --workers 0: must be >= 1"], proc.stderr
    assert not any(tmp_path.iterdir())


def test_an_unwritable_out_folder_fails_in_one_line_before_any_kernel():
    proc = subprocess.run([sys.executable, "-m", "regen_suspension.workflow.batch", "--out", "/proc/no-such-folder/runs"],
                          capture_output=True, text=True, timeout=120)
    lines = [ln for ln in proc.stderr.splitlines() if ln.strip()]
    assert proc.returncode == 2 and len(lines) == 1, proc.stderr
    assert lines[0].startswith("error: --out /proc/no-such-folder/runs: cannot write there"), lines[0]


def test_a_failing_notebook_keeps_its_executed_notebook_and_no_partial_figures(tmp_path, monkeypatch):
    """A notebook that saves a figure and then fails: its executed notebook and HTML stay, its figure
    does not land, and the previous good set of that notebook is left as it was."""
    src = tmp_path / "nbs"
    src.mkdir()
    nb = nbformat.v4.new_notebook()
    nb.metadata["kernelspec"] = {"name": "python3", "display_name": "Python 3", "language": "python"}
    params = nbformat.v4.new_code_cell('out_dir = ""\nfail = False')
    params.metadata["tags"] = ["parameters"]
    nb.cells = [params, nbformat.v4.new_code_cell(
        "from pathlib import Path\n(Path(out_dir) / 'figures').mkdir(parents=True, exist_ok=True)\n"
        "(Path(out_dir) / 'figures' / 'one.png').write_bytes(b'png')\nassert not fail, 'this case fails'")]
    nbformat.write(nb, str(src / "toy.ipynb"))
    monkeypatch.setattr(batch, "NOTEBOOK_DIR", src)
    out = tmp_path / "out"
    ok, msg = batch.run_chapter("toy", out, {})
    assert ok and (out / "figures" / "one.png").read_bytes() == b"png"
    (out / "figures" / "one.png").write_bytes(b"good")  # the good set of the first run
    ok, msg = batch.run_chapter("toy", out, {"fail": True})
    assert not ok and "FAILED" in msg and "this case fails" in msg
    assert (out / "toy.ipynb").is_file() and "this case fails" in (out / "toy.html").read_text()
    assert (out / "figures" / "one.png").read_bytes() == b"good"
    assert not (out / ".staging" / "toy").exists()


def test_the_later_chapters_kernels_are_compiled_ahead_and_only_theirs():
    """The batch compiles the vehicle kernels of the chapters that start later beside the first ones: a
    process that ran compile_ahead for the half car holds its kernel and not the full car's (checked in
    a fresh process, so no kernel this test process compiled can make it pass)."""
    assert batch.ahead_kinds(["05_feasibility_summary", "07_vehicle_models"]) == ("full", "half")
    assert batch.ahead_kinds(["04_energy_regeneration", "05_feasibility_summary"]) == ()
    assert batch.ahead_kinds(["06_design_space"]) == ("stream",)  # its grid sweep's streamed quarter car
    code = ("from regen_suspension import integrator, jit_cache, unrolled\n"
            "from regen_suspension.workflow import batch\n"
            "batch.compile_ahead(('half', 'stream'))\n"
            "from regen_suspension import road_pass\n"
            "r = unrolled.runs()\n"
            "print(jit_cache.compiled(r[(2, 2)]), jit_cache.compiled(r[(3, 4)]), jit_cache.compiled(r[(1, 1)]),\n"
            "      jit_cache.compiled(road_pass.absorb), jit_cache.compiled(integrator.run_one))")
    res = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=600)
    assert res.returncode == 0, res.stderr[-2000:]
    # the half car's loop, not the full car's; the stream's quarter car: its loop and the stream's reduction; no
    # case on the generic kernel
    assert res.stdout.split() == ["True", "False", "True", "True", "False"]


def _stream(name, text):
    return nbformat.v4.new_output("stream", name=name, text=text)


def test_a_cells_printing_compares_alike_however_the_kernel_split_it_into_messages(tmp_path):
    from nbclient import NotebookClient

    # the kernel's output thread flushes every few ms: a pause between two prints sends them as two messages,
    # and nbclient keeps one output per message (nbval, whose run is the baseline, merges them)
    nb = nbformat.v4.new_notebook(cells=[nbformat.v4.new_code_cell("import time\nprint('a')\ntime.sleep(0.5)\nprint('b')")])
    NotebookClient(nb, kernel_name="python3", timeout=60, kernel_manager_class=batch.IPCKernelManager).execute()
    split = nb.cells[0]
    assert [o.output_type for o in split.outputs] == ["stream", "stream"], split.outputs
    merged = nbformat.v4.new_code_cell("", outputs=[_stream("stdout", "a\nb\n")])
    assert batch._signature(split, tmp_path) == batch._signature(merged, tmp_path) == [("stream", "stdout", "a\nb\n")]
    # what was printed still counts, and stderr stays apart from stdout
    other = nbformat.v4.new_code_cell("", outputs=[_stream("stdout", "a\n"), _stream("stdout", "c\n")])
    assert batch._signature(other, tmp_path) != batch._signature(merged, tmp_path)
    mixed = nbformat.v4.new_code_cell("", outputs=[_stream("stdout", "a\n"), _stream("stderr", "w\n"),
                                                   _stream("stdout", "b\n")])
    assert batch._signature(mixed, tmp_path) == [("stream", "stdout", "a\nb\n"), ("stream", "stderr", "w\n")]


@pytest.mark.parametrize("name", batch.CHAPTERS)
def test_committed_notebooks_hold_only_their_checked_outputs(name):
    assert batch.committed_state_problems(NB / f"{name}.ipynb") == []


def test_strip_restores_the_committed_state(tmp_path):
    ref = NB / "04_energy_regeneration.ipynb"
    work = tmp_path / ref.name
    shutil.copy(ref, work)
    nb = nbformat.read(str(work), as_version=4)
    nb.metadata["widgets"] = {"application/vnd.jupyter.widget-state+json": {"state": {}}}
    nb.metadata["language_info"]["version"] = "3.12.9"  # another kernel's Python
    for i, cell in enumerate(nb.cells):  # as a JupyterLab session saves it: every output, every count, new ids
        cell.id = f"saved-{i}"
        if cell.cell_type == "code":
            cell.execution_count = i
            cell.outputs = [nbformat.v4.new_output("display_data", data={"image/png": "iVBORw0KGgo=", "text/plain": "x"}),
                            nbformat.v4.new_output("stream", name="stdout", text="other run\n")]
    nbformat.write(nb, str(work))
    assert len(batch.committed_state_problems(work)) > 10
    n = batch.strip(work, reference=ref)
    assert batch.committed_state_problems(work) == []
    assert n == sum(c.source.startswith(batch.CHECK_MARK) for c in nbformat.read(str(ref), 4).cells if c.cell_type == "code")
    restored, original = nbformat.read(str(work), 4), nbformat.read(str(ref), 4)
    assert [c.get("outputs") for c in restored.cells] == [c.get("outputs") for c in original.cells]
    assert work.read_text(encoding="utf-8") == ref.read_text(encoding="utf-8"), "byte for byte the committed file"


# --------------------------------------------------------------- panels

PANELS = (RW.ForceVelocityPanel, RW.RidePanel, RW.EnergyPanel)


def _far_value(slider):
    return slider.min if abs(slider.value - slider.min) > abs(slider.value - slider.max) else slider.max


# every panel with a target-law and the fixed-Re damper, and the ride panel (the only one that offers it)
# with the conventional damper
CHOICES = [(cls, d) for cls in PANELS for d in ("continuous_asymmetric", "fixed_re")] + [(RW.RidePanel, "conventional")]


@pytest.mark.parametrize("cls, damper", CHOICES, ids=[f"{c.__name__}-{d}" for c, d in CHOICES])
def test_every_enabled_slider_changes_the_panel_and_a_disabled_one_says_why(cls, damper):
    panel = cls(damper=damper)
    sliders = {k: c for k, c in panel.controls.items() if hasattr(c, "continuous_update")}
    assert {"speed_kmh", "re_ohm", "flux_density_t", "road_factor"} <= set(sliders)
    assert all(c.continuous_update is False for c in sliders.values())
    for key, s in sliders.items():
        if s.disabled:
            assert len(panel.notes[key].value) > 20, f"{key} is disabled without a reason"
            continue
        img, before = panel.pngs, panel.result
        old = s.value
        s.value = _far_value(s)
        assert panel.result is not before and panel.pngs != img, f"{cls.__name__}, {damper}: {key} changed nothing"
        assert all(p[:8] == b"\x89PNG\r\n\x1a\n" for p in panel.pngs)
        s.value = old
    # Re acts only on the fixed-Re damper, B on no conventional damper
    assert sliders["re_ohm"].disabled == (damper != "fixed_re" and cls is not RW.ForceVelocityPanel)
    assert sliders["flux_density_t"].disabled == (damper == "conventional")


def test_switching_the_damper_enables_and_disables_re_with_the_reason():
    panel = RW.EnergyPanel(damper="continuous_asymmetric")
    assert panel.controls["re_ohm"].disabled and "controller sets Re" in panel.notes["re_ohm"].value
    panel.controls["damper"].value = "fixed_re"
    assert not panel.controls["re_ohm"].disabled and panel.notes["re_ohm"].value == ""


@pytest.mark.parametrize("cls", PANELS)
def test_panel_shows_a_snapshot_where_no_widget_can_render(cls):
    import base64

    panel = cls()
    first = panel.pngs
    panel.controls["speed_kmh"].value = 30.0
    assert panel.pngs != first
    bundle = panel._repr_mimebundle_()
    assert "application/vnd.jupyter.widget-view+json" in bundle  # the live widget in JupyterLab
    html = bundle["text/html"]
    assert "static snapshot" in html and "live in JupyterLab" in html
    assert html.count("<img") == html.count("alt='panel snapshot'") == len(first) == cls.N_FIGURES
    assert all(base64.b64encode(p).decode() in html for p in first)  # the first state, not the current one


def test_a_figure_whose_content_did_not_change_is_not_drawn_again():
    panel = RW.RidePanel()
    left, right = panel.pngs
    panel.controls["speed_kmh"].value = 30.0  # the road changes; the sine transmissibility does not
    assert panel.pngs[0] != left and panel.pngs[1] is right


def test_energy_panel_numbers_follow_the_controls():
    panel = RW.EnergyPanel(damper="fixed_re", re_ohm=40.0)
    low = panel.result["metrics"]["mean_pog_w"]
    panel.controls["road_factor"].value = 2.0  # PSD x2: a linear damper would dissipate x2
    high = panel.result["metrics"]["mean_pog_w"]
    assert 1.5 < high / low < 2.5  # below the threshold fixed Re is linear; the charging branch bends it
    total = sum(panel.result["metrics"][k] for k in ("mean_por_w", "mean_pdiode_w", "mean_prb_w", "mean_pob_w"))
    assert total == pytest.approx(panel.result["metrics"]["mean_pog_w"], rel=1e-9)
    assert np.isfinite(panel.last_update_s)


def test_ride_panel_transmissibility_matches_the_sweep_it_stands_for():
    # the panel's sine transmissibility (6 s settling, one batch with the road case) against the
    # library sweep (12 s settling): 5e-3 relative, since 6 s leaves 0.33 % of the slowest transient
    # (measured; it decays with ~1.7 s) at 8-10 Hz, where the transmissibility is ~0.1
    from regen_suspension import sine_sweep

    for damper in ("conventional", "continuous_symmetric"):
        panel = RW.RidePanel(damper=damper)
        ref = sine_sweep(RW.PANEL_SINE_FREQS_HZ, 0.01, damper)
        assert np.allclose(panel.result["sine"]["acc_trans"], ref["acc_trans"], rtol=5e-3)
        assert not np.allclose(panel.result["sine"]["acc_trans"], ref["acc_trans"], rtol=1e-5)  # it is not the sweep
