"""Figures. The only numeric-side module that imports matplotlib.

Every function takes computed data (DataFrames from the sweeps and runs) and
returns a :class:`matplotlib.figure.Figure`; :func:`save` writes it as PNG at 150 dpi (and SVG or
PDF on request), :class:`FigureSet` does so for a notebook and lists what it wrote.
Titles carry the thesis figure number they reproduce.
"""
from __future__ import annotations

from pathlib import Path

import matplotlib.pyplot as plt
import numpy as np

from . import dampers as D
from .paths import check_formats
from .roads import ISO8608_GD_N0_M3, N0_CYCLES_PER_M
from .sweeps import curve


STYLE = {
    "conventional": dict(color="black", ls="-", label="conventional (2.2.1)"),
    "discontinuous_asymmetric": dict(color="tab:blue", ls="--", label="discontinuous asymmetric (EM)"),
    "continuous_asymmetric": dict(color="tab:orange", ls="-", label="continuous asymmetric (2.4.24)"),
    "continuous_symmetric": dict(color="tab:green", ls="-.", label="continuous symmetric (2.4.25)"),
    "discontinuous_asymmetric (voltage_switched)": dict(color="tab:red", ls="--",
                                                        label="EM targeting (2.2.1), voltage-switched (Re clamped at 0)"),
    "discontinuous_asymmetric (as_printed)": dict(color="tab:purple", ls="-.",
                                                  label="EM targeting (2.2.1), as printed (2.4.22)/(2.4.23)"),
    "discontinuous_asymmetric (feasible policy)": dict(color="tab:blue", ls=":", lw=2.5,
                                                       label="EM targeting (2.2.1), feasible policy"),
}


#: house style of every figure: paper-ready sizes (legends >= 9 pt)
RC = {"font.size": 10, "axes.titlesize": 10.5, "axes.labelsize": 10, "legend.fontsize": 9,
      "xtick.labelsize": 9, "ytick.labelsize": 9, "figure.dpi": 100, "savefig.dpi": 150}
MIN_LEGEND_PT = 9.0
DPI = 150  # PNG resolution, dots per inch


def use_style() -> None:
    """Apply :data:`RC` to matplotlib (the notebooks call this once)."""
    plt.rcParams.update(RC)


def _legible(fig) -> None:
    """Raise every legend's text to at least :data:`MIN_LEGEND_PT`."""
    legends = list(fig.legends) + [ax.get_legend() for ax in fig.axes if ax.get_legend() is not None]
    for leg in legends:
        for t in leg.get_texts():
            if t.get_fontsize() < MIN_LEGEND_PT:
                t.set_fontsize(MIN_LEGEND_PT)


def save(fig, out_dir, name: str, close: bool = True, formats=("png",)) -> Path:
    """Save ``fig`` as ``out_dir/name.png`` at :data:`DPI` (and ``.svg``/``.pdf`` when asked).

    Legends are raised to at least 9 pt first. The folder is created. Notebooks pass
    ``close=False`` so that the figure is also shown inline. Returns the PNG's path.
    """
    d = Path(out_dir)
    d.mkdir(parents=True, exist_ok=True)
    _legible(fig)
    for fmt in check_formats(formats):
        fig.savefig(d / f"{name}.{fmt}", dpi=DPI, bbox_inches="tight")
    if close:
        plt.close(fig)
    return d / f"{name}.png"


class FigureSet:
    """The figures of one notebook: saved under ``folder`` in the chosen formats, and listed.

    ``figs.save(fig, "fig3.1_acc_transmissibility")`` writes the PNG (plus SVG/PDF when
    ``formats`` asks for them), keeps the figure open for inline display, and records the name,
    so that a notebook can say what it wrote and a test can count it.
    """

    def __init__(self, folder, formats="png"):
        self.folder = Path(folder)
        self.formats = check_formats(formats)
        self.names: list[str] = []

    def save(self, fig, name: str) -> Path:
        path = save(fig, self.folder, name, close=False, formats=self.formats)
        self.names.append(name)
        return path

    def __len__(self):
        return len(self.names)


def settings_note(**values) -> str:
    """``", B = 1.5 T, seed 7"``: the settings that differ from the defaults, for figure titles.

    Each keyword is ``name=(value, default, format)``; only the changed ones are listed.
    """
    parts = [fmt.format(v) for v, default, fmt in values.values() if v != default]
    return (", " + ", ".join(parts)) if parts else ""


def force_velocity(zdot_mps=None, laws=None, title="Damper force-velocity characteristics (Figs. 2.2, 2.8, 2.9)"):
    """F(Zdot) of the damper laws."""
    z = np.linspace(-1.0, 1.0, 801) if zdot_mps is None else np.asarray(zdot_mps)
    laws = laws or {"conventional": D.PiecewiseLinearLaw(), "continuous_asymmetric": D.ContinuousAsymmetricLaw(),
                    "continuous_symmetric": D.ContinuousSymmetricLaw()}
    fig, ax = plt.subplots(figsize=(7, 4.5))
    for name, law in laws.items():
        ax.plot(z, law.force(z), **STYLE.get(name, {"label": name}))
    ax.axhline(0, color="0.7", lw=0.8)
    ax.axvline(0, color="0.7", lw=0.8)
    ax.set_xlabel("relative velocity $\\dot Z$ (m/s), compression +")
    ax.set_ylabel("damping force (N)")
    ax.set_title(title)
    ax.legend()
    ax.grid(alpha=0.3)
    return fig


def sweep_curves(sweeps: dict, column: str, ylabel: str, title: str, logy: bool = False):
    """One column of several sine sweeps (DataFrames indexed by freq_hz) against frequency."""
    fig, ax = plt.subplots(figsize=(7, 4.5))
    for name, df in sweeps.items():
        style = dict(STYLE.get(name, {"label": name}))
        ax.plot(df.index, df[column], **style)
    ax.set_xlabel("frequency (Hz)")
    ax.set_ylabel(ylabel)
    if logy:
        ax.set_yscale("log")
    ax.set_title(title)
    ax.legend()
    ax.grid(alpha=0.3)
    return fig


def speed_curves(table, road_name: str, column: str, ylabel: str, title: str, dampers=None):
    """One speed-sweep column against speed, one line per damper, for one road."""
    dnames = table.index.get_level_values("damper_name")
    roads = table.index.get_level_values("road_name")
    names = dampers or list(dict.fromkeys(dnames[roads == road_name]))
    fig, ax = plt.subplots(figsize=(7, 4.5))
    for name in names:
        c = curve(table, road_name, name)[column]
        ax.plot(c.index, c.to_numpy(), marker="o", **STYLE.get(name, {"label": name}))
    ax.set_xlabel("vehicle speed (km/h)")
    ax.set_ylabel(ylabel)
    ax.set_title(title)
    ax.legend()
    ax.grid(alpha=0.3)
    return fig


def power_split_bars(metrics_rows: dict, title: str):
    """Stacked mean power split (W) for several runs: {label: metrics Series}."""
    parts = [("mean_pob_w", "battery $E_b|i|$", "tab:green"), ("mean_por_w", "$R_c + R_e$ heat", "tab:red"),
             ("mean_pdiode_w", "diodes $E_d|i|$", "tab:purple"), ("mean_prb_w", "battery resistance $r_b i^2$", "tab:gray")]
    labels = list(metrics_rows)
    fig, ax = plt.subplots(figsize=(7, 4.5))
    bottom = np.zeros(len(labels))
    for key, lab, col in parts:
        vals = np.array([float(metrics_rows[k].get(key, np.nan)) for k in labels])
        ax.bar(labels, vals, bottom=bottom, label=lab, color=col)
        bottom += np.nan_to_num(vals)
    pog = [float(metrics_rows[k].get("mean_pog_w", np.nan)) for k in labels]
    ax.plot(labels, pog, "k_", ms=30, mew=2, label="mean POG")
    ax.set_ylabel("mean power (W)")
    ax.set_title(title)
    ax.legend(fontsize=8)
    ax.grid(alpha=0.3, axis="y")
    return fig


def psd_curves(psds: dict, column: str, ylabel: str, title: str, fmax: float = 30.0, band_hz=None,
               fmin: float = 0.1):
    """PSDs (DataFrames indexed by freq_hz) on log axes.

    The axis spans ``[fmin, fmax]`` Hz cut to ``band_hz`` (the road input's temporal band at
    that speed, ``road.band_hz(speed)``), so the figure shows no cliff where the road's spectrum
    ends: beyond the band edge a PSD only falls by decades of numerical noise.
    """
    lo, hi = fmin, fmax
    if band_hz is not None:
        lo, hi = max(lo, band_hz[0]), min(hi, band_hz[1])
    fig, ax = plt.subplots(figsize=(7, 4.5))
    top = []
    for name, df in psds.items():
        sel = (df.index >= lo) & (df.index <= hi)
        ax.loglog(df.index[sel], df[column][sel], **STYLE.get(name, {"label": name}))
        top.append(df[column][sel].max())
    ax.set_xlim(lo, hi)
    if top:  # at most 5 decades below the highest peak: the rest is the band's far tail
        ymax = max(top)
        ax.set_ylim(max(ax.get_ylim()[0], ymax * 1e-5), ymax * 2.0)
    ax.set_xlabel("frequency (Hz)")
    ax.set_ylabel(ylabel)
    ax.set_title(title)
    ax.legend()
    ax.grid(alpha=0.3, which="both")
    return fig


def road_psd(roads: dict, iso_classes=("A", "B", "C", "D", "E"), title="Road PSD: stand-in vs ISO 8608 (in place of Fig. 2.10)"):
    """Spatial displacement PSDs of random roads with the ISO 8608 class boundaries."""
    n = np.geomspace(0.01, 10, 400)
    fig, ax = plt.subplots(figsize=(7, 4.5))
    for c in iso_classes:
        g = ISO8608_GD_N0_M3[c] * (n / N0_CYCLES_PER_M) ** -2
        ax.loglog(n, g, color="0.75", lw=0.8)
        ax.text(n[-1], g[-1], f" {c}", color="0.5", va="center", fontsize=8)
    for name, road in roads.items():
        ax.loglog(n, road.psd(n), lw=2, label=name)
    ax.set_xlabel("spatial frequency n (cycles/m)")
    ax.set_ylabel("displacement PSD $G_d(n)$ (m$^3$)")
    ax.set_title(title)
    ax.legend()
    ax.grid(alpha=0.3, which="both")
    return fig


def time_history(run, t_window_s: float, title: str):
    """Steady-state time history: Zdot, E_in, i and Re, and the circuit mode below (Figs. 3.7-3.10).

    The charging threshold |E_in| = E_ch is drawn on the E_in panel; the mode (shunt A-C or
    charging A-B) has its own strip, so the panels stay readable whatever share of the time the
    circuit charges. The title gives that share.
    """
    df = run.df.loc[run.df.index[-1] - t_window_s:]
    fig, axes = plt.subplots(5, 1, figsize=(7, 8.6), sharex=True, gridspec_kw={"height_ratios": [3, 3, 3, 3, 1]})
    spec = [("zdot_mps", "$\\dot Z$ (m/s)"), ("ein_v", "$E_{in}$ (V)"), ("current_a", "$i$ (A)"), ("re_ohm", "$R_e$ ($\\Omega$)")]
    for ax, (col, lab) in zip(axes, spec):
        ax.plot(df.index, df[col], lw=1.2)
        ax.set_ylabel(lab)
        ax.grid(alpha=0.3)
    eth = run.circuit.threshold_v
    for sgn in (1, -1):
        axes[1].axhline(sgn * eth, color="tab:green", ls="--", lw=0.9, label="$\\pm E_{ch}$" if sgn > 0 else None)
    axes[1].legend(loc="upper right")
    mode = df["mode"].to_numpy()
    axes[-1].step(df.index, mode, where="post", color="tab:green", lw=1.2)
    axes[-1].set_yticks([0, 1], ["shunt", "charging"])
    axes[-1].set_ylim(-0.3, 1.3)
    axes[-1].grid(alpha=0.3)
    axes[-1].set_xlabel("time (s)")
    share = float(np.mean(mode == 1))
    axes[0].set_title(f"{title}; charging {100 * share:.0f} % of the time")
    return fig
