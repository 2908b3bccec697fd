"""Figures good enough for a paper: resolution, legends, PSD axes, the mode strip, labels, paths."""
import os

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import pytest  # noqa: E402

import regen_suspension as rs  # noqa: E402
from regen_suspension import paths  # noqa: E402
from regen_suspension import plotting as P  # noqa: E402


def test_save_writes_150_dpi_png_and_the_formats_asked_for(tmp_path):
    from PIL import Image

    fig, ax = plt.subplots(figsize=(4, 3))
    ax.plot([0, 1], [0, 1], label="a line")
    ax.legend(fontsize=6)
    P.save(fig, tmp_path, "f", close=False, formats="png,svg,pdf")
    assert {p.suffix for p in tmp_path.iterdir()} == {".png", ".svg", ".pdf"}
    assert min(Image.open(tmp_path / "f.png").info["dpi"]) >= 149.9
    assert all(t.get_fontsize() >= 9 for t in ax.get_legend().get_texts())  # raised from 6 pt
    plt.close(fig)
    with pytest.raises(ValueError, match=r"unknown format\(s\) \['jpg'\]"):
        paths.check_formats("png,jpg")


def test_psd_axes_stop_at_the_road_band_and_span_few_decades():
    road = rs.offroad_road()
    run = rs.simulate(road, rs.conventional(), 30.0, 60.0)
    psd = rs.road_psds(run)
    band = road.band_hz(30.0)
    assert band[1] == pytest.approx(10 * 30 / 3.6)  # 83.3 Hz: below the 90 Hz of the axis asked for
    fig = P.psd_curves({"conventional": psd}, "psd_tyre_n2_per_hz", "PSD", "t", fmax=90.0, band_hz=band)
    ax = fig.axes[0]
    lo, hi = ax.get_xlim()
    assert lo == pytest.approx(max(0.1, band[0])) and hi == pytest.approx(band[1])
    y0, y1 = ax.get_ylim()
    assert np.log10(y1 / y0) <= 5.5  # the whole-band plot spanned 12 decades through the band-edge cliff
    x = ax.lines[0].get_xdata()
    assert x.min() >= lo and x.max() <= hi
    plt.close(fig)


def test_time_history_shows_the_mode_in_a_strip_not_shading():
    from matplotlib.collections import PolyCollection

    run = rs.simulate(rs.SineRoad(0.025, 9.0), rs.regenerative())
    fig = P.time_history(run, 2 / 9.0, "Fig. 3.10")
    assert len(fig.axes) == 5 and [t.get_text() for t in fig.axes[-1].get_yticklabels()] == ["shunt", "charging"]
    assert not any(isinstance(c, PolyCollection) for ax in fig.axes for c in ax.collections)
    assert "charging" in fig.axes[0].get_title() and "% of the time" in fig.axes[0].get_title()
    plt.close(fig)


def test_labels_carry_the_values_in_use():
    assert rs.city_road().scaled(2.0).name == "city (two-slope stand-in) x2"
    assert rs.offroad_road().scaled(2.0).name == "off-road (two-slope stand-in x1.5) x2"
    assert rs.city_road(stand_in="single_slope").name == "city (single-slope stand-in)"
    assert rs.city_road().scaled(2.0).road_factor == 2.0 and rs.offroad_road().scaled(2.0).road_factor == 3.0
    assert rs.city_road(road_factor=1.0).name == "city (two-slope stand-in)"
    note = P.settings_note(b=(1.5, 1.37, "B = {:g} T"), seed=(2008, 2008, "seed {}"))
    assert note == ", B = 1.5 T"
    assert rs.sweeps.damper_label(rs.fixed_re(40.0)) == "fixed_re 40 ohm"


def test_outputs_land_in_the_runs_folder_whatever_the_working_directory(tmp_path, monkeypatch):
    monkeypatch.setenv("REGEN_RUNS_DIR", str(tmp_path / "runs"))
    monkeypatch.chdir(tmp_path)
    assert paths.output_dir("") == tmp_path / "runs"
    monkeypatch.chdir(paths.notebook_dir())  # where JupyterLab runs a notebook
    assert paths.output_dir("") == tmp_path / "runs"
    assert paths.output_dir("some/where") == paths.repo_root() / "some" / "where"
    os.rmdir(paths.repo_root() / "some" / "where")
    os.rmdir(paths.repo_root() / "some")
    monkeypatch.delenv("REGEN_RUNS_DIR")
    assert paths.runs_dir() == paths.repo_root() / "runs"
