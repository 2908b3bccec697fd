"""Every number the thesis quotes, next to this workbook's value.

The thesis's numbers live in ``data/thesis_values.csv`` (id, section, what
is measured, condition, unit, value or range, kind). This module computes the
workbook's value for each id and returns one table with the relative
difference; nothing is typed by hand.

Kinds: ``model`` (follows from the model alone), ``consistency`` (a stated
input checked against its own derivation), ``calibration`` (a target the
city-road stand-in was fitted to: agreement is by construction), ``road``
(an out-of-sample prediction on the stand-in roads) and ``literature``
(a number from the thesis's literature review).
"""
from __future__ import annotations

import math

import numpy as np
import pandas as pd

from . import dampers as D
from .metrics import road_psds
from .parameters import generator_report, natural_frequencies_hz, thesis_circuit, thesis_generator, thesis_vehicle
from .roads import SineRoad, city_road, data_dir, offroad_road
from .simulation import simulate
from .sweeps import curve, sine_sweep, speed_sweep

SPEEDS_KMH = (10, 20, 30, 40, 50, 60, 70, 80)
DAMPERS = ("conventional", "discontinuous_asymmetric", "continuous_asymmetric", "continuous_symmetric")


def thesis_values() -> pd.DataFrame:
    """The thesis's quoted numbers (``data/thesis_values.csv``), indexed by id."""
    return pd.read_csv(data_dir() / "thesis_values.csv").set_index("id")


def errata() -> pd.DataFrame:
    """The errata table (``data/errata.csv``), indexed by id."""
    return pd.read_csv(data_dir() / "errata.csv").set_index("id")


def crossover_speed(speeds, a, b) -> float:
    """First speed (linear interpolation) at which ``a - b`` turns from < 0 to >= 0; NaN if it never does."""
    s = np.asarray(speeds, float)
    d = np.asarray(a, float) - np.asarray(b, float)
    for k in range(1, d.size):
        if d[k - 1] < 0.0 <= d[k]:
            return float(s[k - 1] + (s[k] - s[k - 1]) * (-d[k - 1]) / (d[k] - d[k - 1]))
    return math.nan


class Studies:
    """The runs behind the comparison, computed once and kept for notebooks and figures.

    Attributes (DataFrames): ``sine_conv``, ``sine_disc_thesis``,
    ``sine_disc_feasible`` (sine sweeps, 0.01 m), ``speed`` (speed sweep:
    both roads x four dampers), ``psd_city_50`` (tyre and acceleration PSDs).
    """

    def __init__(self, speeds_kmh=SPEEDS_KMH, road_length_m: float | None = None, sine_freqs_hz=None):
        self.speeds = tuple(float(s) for s in speeds_kmh)
        self.city = city_road(length_m=road_length_m)
        self.offroad = offroad_road(length_m=road_length_m)
        f = np.round(np.arange(0.5, 15.0001, 0.1), 6) if sine_freqs_hz is None else np.asarray(sine_freqs_hz, float)
        self.sine_freqs = f
        self.sine_conv = sine_sweep(f, 0.01, D.conventional())
        self.sine_disc_thesis = sine_sweep(f, 0.01, D.regenerative("discontinuous_asymmetric", "thesis"))
        self.sine_disc_feasible = sine_sweep(f, 0.01, D.regenerative("discontinuous_asymmetric", "feasible"))
        self.speed = speed_sweep(self.speeds, [self.city, self.offroad], list(DAMPERS))
        psd = {}
        for name in ("discontinuous_asymmetric", "continuous_symmetric"):
            psd[name] = road_psds(simulate(self.city, D.damper(name), 50.0))
        self.psd_city_50 = pd.concat(psd, axis=1)
        self.car_poor_road = simulate(self.offroad, D.conventional(), 13.4 * 3.6).metrics()

    def series(self, road, damper, column) -> pd.Series:
        """A speed-sweep column for one road and damper, indexed by speed."""
        return curve(self.speed, road.name, damper)[column]

    def policy_comparison(self, speeds_kmh=(10.0, 30.0, 50.0, 80.0)) -> pd.DataFrame:
        """:func:`policy_comparison` on this study's city road."""
        return policy_comparison(self.city, speeds_kmh)

    def inductance_study(self, freqs_hz=(1.0, 9.0), amplitude_m: float = 0.01) -> pd.DataFrame:
        """:func:`inductance_study` (independent of the roads)."""
        return inductance_study(freqs_hz, amplitude_m)


#: the parameters every number of the comparison table is computed at
THESIS_PARAMETERS = {"flux_density_t": 1.37, "road_factor": 1.0, "seed": 2008}


def captioned(table: pd.DataFrame, **notebook_parameters):
    """``table`` as a pandas Styler whose caption says it is at the thesis's parameters.

    The comparison never follows a notebook's parameters (the thesis quotes its numbers for its own);
    where the notebook runs at other values (``flux_density_t``, ``road_factor``, ``seed``), the caption
    names them.
    """
    differ = {k: v for k, v in notebook_parameters.items() if k in THESIS_PARAMETERS and v != THESIS_PARAMETERS[k]}
    text = ("Thesis vs workbook, always at the thesis's own parameters (B = 1.37 T, road factor 1, seed 2008, "
            "Table 2.3 vehicle): it does not follow this notebook's parameters.")
    if differ:
        text += " This notebook's figures use " + ", ".join(f"{k} = {v:g}" for k, v in differ.items()) + "."
    return table.style.set_caption(text).format(precision=4, na_rep="")


def feasibility_claims(sp: pd.DataFrame, city_name: str, offroad_name: str, generator=None) -> pd.DataFrame:
    """Each road- and generator-dependent conclusion of section 5.2 with the number behind it.

    ``sp`` is a :func:`speed_sweep` over both roads with the conventional and the three regenerative
    dampers; the sine sweeps are run here with ``generator``. Returns one row per conclusion:
    ``conclusion, number, verdict``.
    """
    g = generator or thesis_generator()
    f = np.round(np.arange(0.5, 15.0001, 0.1), 6)
    conv = sine_sweep(f, 0.01, D.conventional(), generator=g)["acc_trans"]
    disc_v = sine_sweep(f, 0.01, D.regenerative("discontinuous_asymmetric", "thesis"), generator=g)["acc_trans"]
    rel_sym = sine_sweep(f, 0.01, D.regenerative("continuous_symmetric"), generator=g)["rel_trans"]
    rel_asy = sine_sweep(f, 0.01, D.regenerative("continuous_asymmetric"), generator=g)["rel_trans"]

    def ser(road, d, col):
        return curve(sp, road, d)[col]

    rows = []

    def claim(text, number, verdict):
        rows.append({"conclusion": text, "number": number, "verdict": verdict})

    gap = float((disc_v / conv - 1.0).abs().max())
    claim("the asymmetric regenerative damper rides like the conventional one (harmonic input)",
          f"feasible policy: identical by construction; thesis policy: up to {100 * gap:.0f} % higher "
          f"acceleration transmissibility", "supported with the feasible policy; contradicted with the thesis's")
    band = (f > 7) & (f < 11)
    s7, a7 = rel_sym[band].max(), rel_asy[band].max()
    claim("the symmetric system amplifies rattle space around the wheel-hop frequency",
          f"relative transmissibility 7-11 Hz: symmetric {s7:.2f} vs asymmetric {a7:.2f}",
          "supported" if s7 > a7 else "contradicted")
    r = ser(city_name, "continuous_symmetric", "rms_acc_mps2") / ser(city_name, "conventional", "rms_acc_mps2")
    claim("city road: the symmetric system reduces overall RMS acceleration",
          f"symmetric / conventional RMS: {r.min():.3f}-{r.max():.3f}",
          "supported" if (r < 1).all() else ("partly" if (r < 1).any() else "contradicted"))
    pog = ser(city_name, "continuous_asymmetric", "rms_pog_w")
    claim("POG and POB increase steadily with speed",
          f"city RMS POG {pog.iloc[0]:.1f} -> {pog.iloc[-1]:.1f} W ({pog.index[0]:g} -> {pog.index[-1]:g} km/h)",
          "supported" if np.all(np.diff(pog.to_numpy()) > 0) else "contradicted")
    ratio = ser(offroad_name, "continuous_asymmetric", "rms_pog_w") / pog
    claim("POG and POB increase with road roughness", f"off-road / city RMS POG: {ratio.min():.2f}-{ratio.max():.2f}",
          "supported" if (ratio > 1).all() else "contradicted")
    eff = ser(city_name, "continuous_symmetric", "efficiency_rms")
    claim("city: the symmetric system peaks at 16.8 % efficiency at 30 km/h",
          f"RMS ratio peaks at {eff.max():.3f} at {eff.idxmax():g} km/h",
          "level and location not reproduced" if abs(eff.max() / 0.168 - 1) > 0.1 or eff.idxmax() != 30
          else "supported")
    return pd.DataFrame(rows)


def _source_key() -> str:
    """Hash of everything the studies depend on: the package's source and the data files."""
    import hashlib
    from pathlib import Path

    h = hashlib.sha256()
    for f in sorted(Path(__file__).parent.glob("*.py")) + sorted(p for p in data_dir().iterdir() if p.is_file()):
        h.update(f.name.encode())
        h.update(f.read_bytes())
    return h.hexdigest()[:16]


def studies(cache: bool = True) -> Studies:
    """:class:`Studies` at the thesis's parameters, computed once and kept on disk.

    The chapter notebooks all quote the same comparison; the first to run computes it, the others
    load it from ``runs/.cache/studies-<key>.pkl``. The key hashes the package's source and the
    data files, so any change to either recomputes. ``cache=False`` always computes.
    """
    import os
    import pickle
    import tempfile

    from .paths import cache_dir

    if not cache:
        return Studies()
    path = cache_dir() / f"studies-{_source_key()}.pkl"
    if path.is_file():
        try:
            with open(path, "rb") as fh:
                return pickle.load(fh)
        except Exception:  # a damaged or foreign file is recomputed, never trusted
            pass
    st = Studies()
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, suffix=".tmp")
    with os.fdopen(fd, "wb") as fh:
        pickle.dump(st, fh)
    os.replace(tmp, path)  # atomic: a reader sees the old file or the whole new one
    return st


def policy_comparison(road, speeds_kmh=(10.0, 30.0, 50.0, 80.0)) -> pd.DataFrame:
    """Feasible vs thesis switching policy on ``road``: ride, road load and energy.

    One row per (law, speed) with both policies' RMS acceleration, DLC, mean POB, efficiency and
    charging fraction, and the relative difference thesis / feasible - 1.
    """
    laws = ("discontinuous_asymmetric", "continuous_asymmetric", "continuous_symmetric")
    ds = [D.regenerative(n, pol) for n in laws for pol in ("feasible", "thesis")]
    sw = speed_sweep(list(speeds_kmh), road, ds)
    cols = ["rms_acc_mps2", "dlc", "mean_pob_w", "efficiency_mean", "charging_fraction", "tracking_rel"]
    rows = []
    for n in laws:
        for s in speeds_kmh:
            f = curve(sw, road.name, n).loc[float(s), cols]
            t = curve(sw, road.name, f"{n} (thesis)").loc[float(s), cols]
            row = {"law": n, "speed_kmh": float(s)}
            for c in cols:
                row[f"{c}_feasible"] = float(f[c])
                row[f"{c}_thesis"] = float(t[c])
                if c != "tracking_rel":
                    row[f"{c}_rel_diff"] = float(t[c]) / float(f[c]) - 1.0
            rows.append(row)
    return pd.DataFrame(rows).set_index(["law", "speed_kmh"])

def inductance_study(freqs_hz=(1.0, 9.0), amplitude_m: float = 0.01, models=("n2p", "td_rc")) -> pd.DataFrame:
    """What the coil inductance does to the controlled damper (sine), for each inductance model.

    One row per (inductance model, frequency): the inductance ``le_h``; peak force, acceleration
    transmissibility and mean POB without and with the inductance, and their relative changes; the
    force-tracking error (RMS of F - F* over RMS F*); the electrical time constants L_e / R_loop at
    the largest they reach in the steady state: in charging (at the smallest Re) and in shunt,
    separately in compression and in rebound (tau = L_e c / k^2 there, c the damping the law asks).
    """
    from .metrics import steady_window

    g0 = thesis_generator()
    rb = thesis_circuit().battery_resistance_ohm
    rows = []
    for model in models:
        g1 = thesis_generator(inductance=True, inductance_model=model)
        le, rc = g1.inductance_h, g1.coil_resistance_ohm
        for f in freqs_hz:
            road = SineRoad(amplitude_m, f)
            m0 = simulate(road, D.regenerative(), None, 20.0, generator=g0).metrics()
            r1 = simulate(road, D.regenerative(), None, 20.0, generator=g1)
            m1 = r1.metrics()
            w = steady_window(r1)
            err = w["force_n"] - w["target_n"]
            ch = w["mode"] == 1
            comp, reb = ~ch & (w["zdot_mps"] > 0), ~ch & (w["zdot_mps"] < 0)

            def tau_ms(sel, extra):
                return 1e3 * le / (rc + w["re_ohm"][sel].min() + extra) if sel.any() else np.nan

            tau_ch = tau_ms(ch, rb)
            rows.append({"inductance_model": model, "freq_hz": f, "le_h": le,
                         "peak_force_ideal_n": m0["peak_force_n"], "peak_force_inductive_n": m1["peak_force_n"],
                         "acc_trans_ideal": m0["acc_trans"], "acc_trans_inductive": m1["acc_trans"],
                         "acc_trans_change": m1["acc_trans"] / m0["acc_trans"] - 1.0,
                         "mean_pob_ideal_w": m0["mean_pob_w"], "mean_pob_inductive_w": m1["mean_pob_w"],
                         "mean_pob_change": m1["mean_pob_w"] / m0["mean_pob_w"] - 1.0,
                         "tracking_rel_inductive": float(np.sqrt(np.mean(err**2)) / np.sqrt(np.mean(w["target_n"] ** 2))),
                         "tau_charging_max_ms": tau_ch, "omega_tau_charging": 2 * math.pi * f * tau_ch / 1e3,
                         "tau_shunt_compression_max_ms": tau_ms(comp, 0.0), "tau_shunt_rebound_max_ms": tau_ms(reb, 0.0)})
    return pd.DataFrame(rows).set_index(["inductance_model", "freq_hz"])


def inductance_road_effect(speed_kmh: float = 50.0, models=("n2p", "td_rc")) -> pd.DataFrame:
    """The inductance's effect on the ride, the road load and the harvest on the city stand-in.

    One row per inductance model: RMS acceleration, DLC and mean POB without and with the
    inductance (continuous asymmetric damper, feasible policy), and the relative changes.
    """
    road = city_road()
    ideal = simulate(road, D.regenerative(), speed_kmh, generator=thesis_generator()).metrics()
    rows = []
    for model in models:
        m = simulate(road, D.regenerative(), speed_kmh,
                     generator=thesis_generator(inductance=True, inductance_model=model)).metrics()
        row = {"inductance_model": model}
        for col in ("rms_acc_mps2", "dlc", "mean_pob_w", "tracking_rel"):
            row[f"{col}_ideal"], row[f"{col}_inductive"] = ideal[col], m[col]
            if col != "tracking_rel":
                row[f"{col}_change"] = m[col] / ideal[col] - 1.0
        rows.append(row)
    return pd.DataFrame(rows).set_index("inductance_model")


def workbook_values(st: Studies) -> dict:
    """This workbook's value for every id of ``thesis_values.csv``: {id: (value, how)}."""
    v = thesis_vehicle()
    g = thesis_generator()
    c = thesis_circuit()
    fb, fw = natural_frequencies_hz(v)
    rep = generator_report(g)
    law = D.PiecewiseLinearLaw()
    out = {
        "fn_body_hz": (fb, "eigenvalues of M^-1 K"),
        "fn_wheel_hz": (fw, "eigenvalues of M^-1 K"),
        "peak_acc_freq_hz": (float(st.sine_conv["acc_trans"].idxmax()), "argmax of the sine sweep (0.1 Hz grid)"),
        "knee_force_comp_n": (law.knee_forces_n[0], "C1 a1"),
        "knee_force_reb_n": (-law.knee_forces_n[1], "-C3 a2"),
        "td_ms": (1e3 * rep.loc["electrical time constant", "derived"], "(2.4.31)"),
        "rc_ohm": (rep.loc["coil resistance", "derived"], "L mu / A"),
        "wire_length_m": (rep.loc["wire length", "derived"], "2 pi Rave N, N = Lc Tc Psi / A"),
        "coil_mass_kg": (rep.loc["coil mass", "derived"], "L A rho_c"),
        "charge_threshold_v": (c.threshold_v, "E_b + E_d"),
        "lit_kt_over_weight_per_m": (v.kt_n_per_m / v.static_tyre_load_n, "Kt / W"),
        "lit_mass_ratio": (v.ms_kg / v.mu_kg, "Ms / Mu"),
    }
    band = (st.sine_freqs >= 7.0) & (st.sine_freqs <= 11.0)
    gap = (st.sine_disc_thesis["acc_trans"] / st.sine_conv["acc_trans"] - 1.0).abs()[band]
    out["em_vs_conv_gap"] = (float(gap.max()), f"max over 7-11 Hz, at {gap.idxmax():g} Hz")
    gap_all = (st.sine_disc_thesis["acc_trans"] / st.sine_conv["acc_trans"] - 1.0).abs()
    out["em_vs_conv_gap_all"] = (float(gap_all.max()), f"max over 0.5-15 Hz, at {gap_all.idxmax():g} Hz")

    city, off = st.city, st.offroad
    conv = "conventional"
    out["rms_acc_city_10"] = (st.series(city, conv, "rms_acc_mps2").loc[10.0], "speed sweep")
    out["rms_acc_city_80"] = (st.series(city, conv, "rms_acc_mps2").loc[80.0], "speed sweep")
    sp = np.array(st.speeds)
    out["sym_rms_acc_crossover_offroad_kmh"] = (
        crossover_speed(sp, st.series(off, "continuous_symmetric", "rms_acc_mps2"),
                        st.series(off, "continuous_asymmetric", "rms_acc_mps2")), "interpolated sign change")
    out["sym_dlc_crossover_city_kmh"] = (
        crossover_speed(sp, st.series(city, "continuous_symmetric", "dlc"),
                        st.series(city, "discontinuous_asymmetric", "dlc")), "interpolated sign change")
    out["sym_dlc_crossover_offroad_kmh"] = (
        crossover_speed(sp, st.series(off, "continuous_symmetric", "dlc"),
                        st.series(off, "discontinuous_asymmetric", "dlc")), "interpolated sign change")
    psd = st.psd_city_50
    body = (psd.index >= 0.5) & (psd.index <= 2.5)
    pk_sym = psd[("continuous_symmetric", "psd_tyre_n2_per_hz")][body].max()
    pk_dis = psd[("discontinuous_asymmetric", "psd_tyre_n2_per_hz")][body].max()
    out["tyre_psd_peak_sym_excess"] = (pk_sym / pk_dis - 1.0, "Welch PSD, 0.1 Hz bins")

    asym, sym = "continuous_asymmetric", "continuous_symmetric"
    pog_off = st.series(off, asym, "rms_pog_w")
    pog_city = st.series(city, asym, "rms_pog_w")
    out["pog_offroad_40"] = (pog_off.loc[40.0], "RMS of E_in i")
    out["pog_city_70"] = (pog_city.loc[70.0], "RMS of E_in i")
    out["pog_ratio_offroad_city_30"] = (pog_off.loc[30.0] / pog_city.loc[30.0], "ratio of RMS POG")
    for key, road, dmp in (("sym_city", city, sym), ("asym_city", city, asym), ("asym_offroad", off, asym),
                           ("sym_offroad", off, sym)):
        eff = st.series(road, dmp, "efficiency_rms")
        out[f"eff_peak_{key}"] = (float(eff.max()), "max over speed of RMS(POB)/RMS(POG)")
        out[f"eff_peak_{key}_kmh"] = (float(eff.idxmax()), "argmax over the 10 km/h grid")
    pod = pd.concat([st.series(city, conv, "mean_pod_w"), st.series(off, conv, "mean_pod_w")])
    out["lit_damper_power_low_w"] = (float(pod.min()), "min mean POD, both roads")
    out["lit_damper_power_high_w"] = (float(pod.max()), "max mean POD, both roads")
    out["lit_car_power_poor_road_w"] = (4 * float(st.car_poor_road["mean_pod_w"]), "4 x mean POD")
    out["lit_common_damper_power_w"] = (st.series(city, conv, "mean_pod_w").loc[50.0], "mean POD")
    return out


def comparison_table(st: Studies | None = None) -> pd.DataFrame:
    """Thesis vs workbook: one row per quoted number.

    Columns: ``section, quantity, condition, unit, kind, thesis_value,
    thesis_low, thesis_high, workbook_value, rel_diff`` (workbook / thesis - 1),
    ``in_range`` (for quoted ranges: the workbook value lies in it) and ``how``.
    """
    st = st or Studies()
    tv = thesis_values()
    vals = workbook_values(st)
    missing = set(tv.index) - set(vals)
    if missing:
        raise KeyError(f"no workbook value for thesis ids {sorted(missing)}")
    df = tv.copy()
    df["workbook_value"] = [vals[i][0] for i in df.index]
    df["how"] = [vals[i][1] for i in df.index]
    df["rel_diff"] = df["workbook_value"] / df["thesis_value"] - 1.0
    has_range = df["thesis_low"].notna() & df["thesis_high"].notna()
    df["in_range"] = np.where(has_range, (df["workbook_value"] >= df["thesis_low"]) & (df["workbook_value"] <= df["thesis_high"]), np.nan)
    cols = ["section", "quantity", "condition", "unit", "kind", "thesis_value", "thesis_low", "thesis_high",
            "workbook_value", "rel_diff", "in_range", "how", "note"]
    return df[cols]


CHAPTER_SECTIONS = {
    2: ("2.", "Table 2"),
    3: ("3.",),
    4: ("4.",),
    5: ("1.", "5."),
}


def chapter_table(table: pd.DataFrame, chapter: int) -> pd.DataFrame:
    """Rows of the comparison table whose thesis section belongs to ``chapter`` (2-5).

    Chapter 5 restates the conclusions with the literature numbers of chapter 1.
    """
    if chapter not in CHAPTER_SECTIONS:
        from .parameters import ParameterError

        raise ParameterError(f"chapter = {chapter!r}: must be one of {tuple(CHAPTER_SECTIONS)}")
    sec = table["section"].astype(str)
    keep = np.zeros(len(table), bool)
    for prefix in CHAPTER_SECTIONS[chapter]:
        keep |= sec.str.startswith(prefix).to_numpy()
    return table[keep]


def format_table(tab: pd.DataFrame) -> str:
    """Plain-text rendering of the comparison table, one row per quoted number."""
    def fmt(x):
        if pd.isna(x):
            return "n/a"
        return f"{x:.4g}"

    lines = [f"{'id':34s} {'kind':11s} {'unit':6s} {'thesis':>10s} {'workbook':>10s} {'rel diff':>9s}  condition"]
    for i, r in tab.iterrows():
        th = fmt(r.thesis_value)
        if pd.notna(r.thesis_low):
            th = f"{fmt(r.thesis_low)}-{fmt(r.thesis_high)}"
        rd = "n/a" if pd.isna(r.rel_diff) else f"{100 * r.rel_diff:+.1f}%"
        lines.append(f"{i:34s} {r.kind:11s} {str(r.unit):6s} {th:>10s} {fmt(r.workbook_value):>10s} {rd:>9s}  {r.condition}")
    return "\n".join(lines)
