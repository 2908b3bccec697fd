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
from .metrics import road_psds, steady_window
from .parameters import (ParameterError, generator_report, natural_frequencies_hz, thesis_circuit, thesis_generator,
                         thesis_vehicle)
from .paths import busy, cache_dir, cached_pickle, source_key
from .roads import (DEFAULT_STAND_IN, STAND_INS, SineRoad, check_stand_in, city_road, city_road_fit, data_dir,
                    ensemble_seeds, offroad_road)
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


def seed_sweep(speeds_kmh, city, offroad, dampers) -> pd.DataFrame:
    """One seed's speed sweep of :class:`Studies` (both roads, ``dampers``), through the sweep cache."""
    return speed_sweep(list(speeds_kmh), [city, offroad], list(dampers), generator=thesis_generator(), cache=True)


def prefetch_seed_sweeps(stand_ins=None, dampers=None, speeds_kmh=SPEEDS_KMH, road_length_m: float | None = None,
                         seeds=None) -> int:
    """Compute into the sweep cache the per-seed sweeps that :class:`Studies` of ``stand_ins`` will ask for.

    The defaults are the road-shape studies of :func:`studies`: :data:`SHAPE_ROADS`, :data:`SHAPE_DAMPERS`.

    The last stand-in's last seed first: the reverse of the order the studies take them, so a process
    that helps another one compute :func:`studies` (see there) meets it only once, and each sweep is
    computed once (under its own lock, :func:`~regen_suspension.paths.computing`); the studies load them.
    Returns how many sweeps were asked for.
    """
    n = 0
    dampers = SHAPE_DAMPERS if dampers is None else dampers
    for stand_in in reversed(tuple(SHAPE_ROADS if stand_ins is None else stand_ins)):
        city = city_road(length_m=road_length_m, stand_in=stand_in)
        offroad = offroad_road(length_m=road_length_m, stand_in=stand_in)
        for sd in reversed(tuple(ensemble_seeds(stand_in) if seeds is None else seeds)):
            seed_sweep(tuple(float(v) for v in speeds_kmh), city.with_(seed=int(sd)), offroad.with_(seed=int(sd)),
                       dampers)
            n += 1
    return n


class Studies:
    """The runs behind the comparison, computed once and kept for notebooks and figures.

    Every road number is an ensemble over the road seeds the stand-in was fitted to
    (:func:`regen_suspension.roads.ensemble_seeds`, 8 seeds): one road realisation is one sample.

    Attributes (DataFrames): ``sine_conv``, ``sine_disc_voltage``, ``sine_disc_feasible``,
    ``sine_disc_printed`` (sine sweeps, 0.01 m; the sine input has no seed), ``speed_by_seed`` (speed
    sweep: both roads x four dampers x every seed, with a ``seed`` index level), ``speed`` (its mean
    over the seeds, indexed like :func:`speed_sweep`), ``psd_by_seed`` and ``psd_city_50`` (tyre and
    acceleration PSDs at 50 km/h, per seed and mean), ``car_poor_road`` (mean POD per seed).

    ``dampers`` and ``with_car`` trim the runs for a study that needs only some rows (the road-shape
    ranges: :data:`SHAPE_DAMPERS`, no car run); a row whose runs are missing cannot be computed on it.
    """

    def __init__(self, speeds_kmh=SPEEDS_KMH, road_length_m: float | None = None, sine_freqs_hz=None,
                 stand_in: str = DEFAULT_STAND_IN, seeds=None, dampers=DAMPERS, with_car: bool = True):
        self.speeds = tuple(float(s) for s in speeds_kmh)
        self.stand_in = check_stand_in(stand_in)
        self.seeds = tuple(int(s) for s in (ensemble_seeds(stand_in) if seeds is None else seeds))
        self.city = city_road(length_m=road_length_m, stand_in=stand_in)
        self.offroad = offroad_road(length_m=road_length_m, stand_in=stand_in)
        f = np.round(np.arange(0.5, 15.0001, 0.1), 6) if sine_freqs_hz is None else np.asarray(sine_freqs_hz, float)
        self.sine_freqs = f
        # the sine input has no road: the stand-ins' studies, and notebook 03's sweeps at the thesis's B, share these
        # through the sweep cache (the same inputs, the generator named as 03 names it)
        g = thesis_generator()
        self.sine_conv = sine_sweep(f, 0.01, D.conventional(), generator=g, cache=True)
        self.sine_disc_voltage = sine_sweep(f, 0.01, D.regenerative("discontinuous_asymmetric", "voltage_switched"),
                                            generator=g, cache=True)
        self.sine_disc_feasible = sine_sweep(f, 0.01, D.regenerative("discontinuous_asymmetric"), generator=g, cache=True)
        self.sine_disc_printed = sine_sweep(f, 0.01, D.regenerative("discontinuous_asymmetric", "as_printed"),
                                            generator=g, cache=True)
        per, psd, car = {}, {}, {}
        for sd in self.seeds:
            c, o = self.city.with_(seed=sd), self.offroad.with_(seed=sd)
            per[sd] = seed_sweep(self.speeds, c, o, dampers)  # 03's sweep on 2008
            psd[sd] = pd.concat({n: road_psds(simulate(c, D.damper(n), 50.0))
                                 for n in ("discontinuous_asymmetric", "continuous_symmetric")}, axis=1)
            if with_car:
                car[sd] = float(simulate(o, D.conventional(), 13.4 * 3.6).metrics()["mean_pod_w"])
        self.speed_by_seed = pd.concat(per, names=["seed"])
        num = self.speed_by_seed.select_dtypes("number")
        self.speed = num.groupby(level=["road_name", "damper_name", "speed_kmh"], sort=False).mean()
        self.psd_by_seed = psd
        self.psd_city_50 = sum(psd.values()) / len(psd)
        self.car_poor_road = pd.Series(car, name="mean_pod_w")

    @property
    def road_label(self) -> str:
        """Which roads the road numbers use, for tables and captions."""
        return f"{STAND_INS[self.stand_in][1]}, mean of {len(self.seeds)} seeds ({self.seeds[0]}-{self.seeds[-1]})"

    def series(self, road, damper, column) -> pd.Series:
        """A speed-sweep column (ensemble mean) for one road and damper, indexed by speed."""
        return curve(self.speed, road.name, damper)[column]

    def seed_matrix(self, road, damper, column) -> np.ndarray:
        """The column per seed: array (seeds, speeds)."""
        t = self.speed_by_seed
        return np.array([curve(t.xs(sd, level="seed"), road.name, damper)[column].to_numpy() for sd in self.seeds])

    def policy_comparison(self, speeds_kmh=(10.0, 30.0, 50.0, 80.0)) -> pd.DataFrame:
        """:func:`policy_comparison` on this study's city road."""
        return policy_comparison(self.city, speeds_kmh)

    def inductance_study(self, freqs_hz=(1.0, 9.0), amplitude_m: float = 0.01) -> pd.DataFrame:
        """:func:`inductance_study` (independent of the roads)."""
        return inductance_study(freqs_hz, amplitude_m)


#: the parameters every number of the comparison table is computed at
THESIS_PARAMETERS = {"flux_density_t": 1.37, "road_factor": 1.0, "seed": 2008, "stand_in": DEFAULT_STAND_IN}


def captioned(table: pd.DataFrame, **notebook_parameters):
    """``table`` as a pandas Styler whose caption says it is at the thesis's parameters.

    The comparison never follows a notebook's parameters (the thesis quotes its numbers for its own);
    where the notebook runs at other values (``flux_density_t``, ``road_factor``, ``seed``), the caption
    names them.
    """
    differ = {k: v for k, v in notebook_parameters.items() if k in THESIS_PARAMETERS and v != THESIS_PARAMETERS[k]}
    text = ("Thesis vs workbook, always at the thesis's own parameters (B = 1.37 T, road factor 1, Table 2.3 vehicle; "
            "road rows on the two-slope stand-in, mean of its 8 seeds with a 95 % interval): it does not follow this "
            "notebook's parameters.")
    if differ:
        text += " This notebook's figures use " + ", ".join(
            f"{k} = {v:g}" if isinstance(v, (int, float)) else f"{k} = {v}" for k, v in differ.items()) + "."
    return table.style.set_caption(text).format(precision=4, na_rep="")


def feasibility_claims(sp: pd.DataFrame, city_name: str, offroad_name: str, generator=None,
                       cache: bool = False) -> pd.DataFrame:
    """Each road- and generator-dependent conclusion of section 5.2 with the number behind it.

    ``sp`` is a :func:`speed_sweep` over both roads with the conventional and the three regenerative
    dampers; the sine sweeps are run here with ``generator`` (kept on disk with ``cache=True``, see
    :func:`~regen_suspension.sweeps.sine_sweep`). Returns one row per conclusion:
    ``conclusion, number, verdict``.
    """
    g = generator or thesis_generator()
    f = np.round(np.arange(0.5, 15.0001, 0.1), 6)
    conv = sine_sweep(f, 0.01, D.conventional(), generator=g, cache=cache)["acc_trans"]
    disc_v = sine_sweep(f, 0.01, D.regenerative("discontinuous_asymmetric", "voltage_switched"), generator=g,
                        cache=cache)["acc_trans"]
    rel_sym = sine_sweep(f, 0.01, D.regenerative("continuous_symmetric"), generator=g, cache=cache)["rel_trans"]
    rel_asy = sine_sweep(f, 0.01, D.regenerative("continuous_asymmetric"), generator=g, cache=cache)["rel_trans"]

    def ser(road, d, col):
        return curve(sp, road, d)[col]

    rows = []

    def claim(text, number, verdict):
        rows.append({"conclusion": text, "number": number, "verdict": verdict})

    gap = float((disc_v / conv - 1.0).abs().max())
    claim("the asymmetric regenerative damper rides like the conventional one (harmonic input)",
          f"feasible policy: identical by construction; voltage-switched policy: up to {100 * gap:.0f} % higher "
          f"acceleration transmissibility", "supported with the feasible policy; contradicted with the voltage-switched one")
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


def studies(cache: bool = True, stand_in: str = DEFAULT_STAND_IN) -> Studies:
    """:class:`Studies` at the thesis's parameters, computed once and kept on disk.

    The chapter notebooks all quote the same comparison; the first to run computes it, the others
    load it from ``runs/.cache/studies-<stand_in>-<key>.pkl``. The key hashes the package's source and the
    data files, so any change to either recomputes. ``cache=False`` always computes. A notebook that
    asks while another process computes them waits for that file (:func:`~regen_suspension.paths.computing`).
    """
    if not cache:
        return Studies(stand_in=stand_in)

    def compute():
        st = Studies(stand_in=stand_in)
        if stand_in == DEFAULT_STAND_IN:  # the other roads that meet the calibration, for the road-shape ranges
            st.shape_studies = tuple(Studies(stand_in=s, sine_freqs_hz=(1.0,), dampers=SHAPE_DAMPERS, with_car=False)
                                     for s in SHAPE_ROADS)
        comparison_table(st)  # kept with the studies, so every notebook reads it instead of recomputing it
        return st

    path = cache_dir() / f"studies-{check_stand_in(stand_in)}-{source_key()}.pkl"
    if stand_in == DEFAULT_STAND_IN and busy(path):
        # another process computes them (make run's first two chapters ask at once): instead of waiting idle, this
        # one computes the road-shape studies' sweeps, the last first, which that process then loads
        prefetch_seed_sweeps()
    return cached_pickle(path, compute)


#: roads besides the default stand-in that meet the four calibration numbers: the band-level road (another PSD
#: shape, 0.23 %) and the bumpy road (another distribution: the two-slope family with bumps and potholes, refitted);
#: the road rows are computed on them too, and their spread is the row's road-shape range
SHAPE_ROADS = ("band_level", "bumpy")
#: the shape roads run the regenerative dampers only: their calibration rows (two of them the conventional damper's)
#: are the ensemble means their own fits stored, from the same runs (:func:`calibration_values`)
SHAPE_DAMPERS = DAMPERS[1:]

POLICY_VARIANTS = ("voltage_switched", "as_printed")  # compared with the default "feasible"


def policy_comparison(road, speeds_kmh=(10.0, 30.0, 50.0, 80.0)) -> pd.DataFrame:
    """The switching policies on ``road``: ride, road load and energy.

    One row per (law, speed) with each policy's RMS acceleration, DLC, mean POB, efficiency,
    charging fraction and tracking error (columns ``<metric>_<policy>``), and for the
    voltage-switched and as-printed policies the relative difference from the feasible one
    (``<metric>_<policy>_rel_diff``).
    """
    laws = ("discontinuous_asymmetric", "continuous_asymmetric", "continuous_symmetric")
    pols = ("feasible",) + POLICY_VARIANTS
    ds = [D.regenerative(n, pol) for n in laws for pol in pols]
    sw = speed_sweep(list(speeds_kmh), road, ds)
    cols = ["rms_acc_mps2", "dlc", "mean_pob_w", "efficiency_mean", "charging_fraction", "tracking_rel"]
    rows = []
    for n in laws:
        for s in speeds_kmh:
            f = curve(sw, road.name, n).loc[float(s), cols]
            row = {"law": n, "speed_kmh": float(s)}
            for c in cols:
                row[f"{c}_feasible"] = float(f[c])
            for pol in POLICY_VARIANTS:
                t = curve(sw, road.name, f"{n} ({pol})").loc[float(s), cols]
                for c in cols:
                    row[f"{c}_{pol}"] = float(t[c])
                    if c != "tracking_rel":
                        row[f"{c}_{pol}_rel_diff"] = float(t[c]) / float(f[c]) - 1.0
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


class _Weighted:
    """The studies' road results as a weighted mean over the seeds (weights sum to 1)."""

    def __init__(self, st: Studies, weights):
        self.st, self.w = st, np.asarray(weights, float)
        self.speeds = np.array(st.speeds)

    def series(self, road, damper, column) -> np.ndarray:
        key = (road.name, damper, column)
        cache = self.st.__dict__.setdefault("_seed_matrices", {})
        if key not in cache:
            cache[key] = self.st.seed_matrix(road, damper, column)
        return self.w @ cache[key]

    def at(self, road, damper, column, speed) -> float:
        return float(self.series(road, damper, column)[list(self.speeds).index(float(speed))])

    def psd(self, damper, column) -> pd.Series:
        """The weighted mean over seeds of one PSD column (the seeds' PSDs stacked once per study)."""
        key = (damper, column)
        cache = self.st.__dict__.setdefault("_psd_matrices", {})
        if key not in cache:
            cols = [self.st.psd_by_seed[sd][key] for sd in self.st.seeds]
            if not all(c.index.equals(cols[0].index) for c in cols):
                raise ValueError(f"PSD {key}: the seeds' frequency grids differ; the roads must share one length")
            cache[key] = (cols[0].index, np.array([c.to_numpy() for c in cols]))
        index, m = cache[key]
        return pd.Series(self.w @ m, index=index, name=key)

    def car(self) -> float:
        return float(self.w @ self.st.car_poor_road.loc[list(self.st.seeds)].to_numpy())


BOOTSTRAP = 2000  # resamples of the seeds for the interval of a derived statistic
CONFIDENCE = 0.95


def _road_stats(st: Studies) -> dict:
    """Road statistics of the comparison: {id: (function of a _Weighted, how, linear)}.

    ``linear``: the statistic is a plain mean over seeds of a per-seed value (its interval is the
    Student-t interval of that mean); otherwise it is computed from ensemble-mean curves (a ratio, a
    crossover, a peak, an argmax) and its interval is a bootstrap over the seeds.
    """
    city, off = st.city, st.offroad
    conv, asym, sym, disc = "conventional", "continuous_asymmetric", "continuous_symmetric", "discontinuous_asymmetric"
    sp = np.array(st.speeds)
    out = {
        "rms_acc_city_10": (lambda v: v.at(city, conv, "rms_acc_mps2", 10), "speed sweep", True),
        "rms_acc_city_80": (lambda v: v.at(city, conv, "rms_acc_mps2", 80), "speed sweep", True),
        "sym_rms_acc_crossover_offroad_kmh": (
            lambda v: crossover_speed(sp, v.series(off, sym, "rms_acc_mps2"), v.series(off, asym, "rms_acc_mps2")),
            "interpolated sign change of the ensemble means", False),
        "sym_dlc_crossover_city_kmh": (
            lambda v: crossover_speed(sp, v.series(city, sym, "dlc"), v.series(city, disc, "dlc")),
            "interpolated sign change of the ensemble means", False),
        "sym_dlc_crossover_offroad_kmh": (
            lambda v: crossover_speed(sp, v.series(off, sym, "dlc"), v.series(off, disc, "dlc")),
            "interpolated sign change of the ensemble means", False),
        "pog_offroad_40": (lambda v: v.at(off, asym, "rms_pog_w", 40), "RMS of E_in i", True),
        "pog_city_70": (lambda v: v.at(city, asym, "rms_pog_w", 70), "RMS of E_in i", True),
        "pog_ratio_offroad_city_30": (lambda v: v.at(off, asym, "rms_pog_w", 30) / v.at(city, asym, "rms_pog_w", 30),
                                      "ratio of the ensemble-mean RMS POG", False),
        "lit_damper_power_low_w": (lambda v: float(min(v.series(city, conv, "mean_pod_w").min(),
                                                       v.series(off, conv, "mean_pod_w").min())),
                                   "min mean POD, both roads", False),
        "lit_damper_power_high_w": (lambda v: float(max(v.series(city, conv, "mean_pod_w").max(),
                                                        v.series(off, conv, "mean_pod_w").max())),
                                    "max mean POD, both roads", False),
        "lit_car_power_poor_road_w": (lambda v: 4.0 * v.car(), "4 x mean POD", True),
        "lit_common_damper_power_w": (lambda v: v.at(city, conv, "mean_pod_w", 50), "mean POD", True),
    }

    def psd_excess(v):
        pk = {}
        for n in (sym, disc):
            x = v.psd(n, "psd_tyre_n2_per_hz")
            pk[n] = x[(x.index >= 0.5) & (x.index <= 2.5)].max()
        return float(pk[sym] / pk[disc] - 1.0)

    out["tyre_psd_peak_sym_excess"] = (psd_excess, "peak of the ensemble-mean Welch PSD, 0.1 Hz bins", False)
    for key, road, dmp in (("sym_city", city, sym), ("asym_city", city, asym), ("asym_offroad", off, asym),
                           ("sym_offroad", off, sym)):
        out[f"eff_peak_{key}"] = (lambda v, r=road, d=dmp: float(np.max(v.series(r, d, "efficiency_rms"))),
                                  "max over speed of the ensemble-mean RMS(POB)/RMS(POG)", False)
        out[f"eff_peak_{key}_kmh"] = (lambda v, r=road, d=dmp: float(sp[np.argmax(v.series(r, d, "efficiency_rms"))]),
                                      "argmax over the 10 km/h grid of the ensemble mean", False)
    return out


def ensemble_interval(st: Studies, fn, linear: bool, confidence: float = CONFIDENCE, n_boot: int = BOOTSTRAP,
                      rng_seed: int = 2008):
    """``(value, low, high, method, per_seed)`` of a road statistic over the seed ensemble.

    ``value`` is the statistic of the ensemble mean. Linear statistics get the Student-t interval of
    the mean of the per-seed values; derived ones the percentile interval of ``n_boot`` bootstrap
    resamples of the seeds (NaN resamples, e.g. no crossover, are left out; if more than half are NaN
    the interval is NaN).
    """
    from scipy import stats

    n = len(st.seeds)
    value = fn(_Weighted(st, np.full(n, 1.0 / n)))
    per_seed = np.array([fn(_Weighted(st, np.eye(n)[q])) for q in range(n)])
    if linear:
        h = stats.t.ppf(0.5 + confidence / 2, n - 1) * np.std(per_seed, ddof=1) / math.sqrt(n)
        return value, value - h, value + h, f"Student t, {n} seeds", per_seed
    rng = np.random.default_rng(rng_seed)
    boots = np.array([fn(_Weighted(st, np.bincount(rng.integers(0, n, n), minlength=n) / n)) for _ in range(n_boot)])
    ok = boots[np.isfinite(boots)]
    if ok.size < n_boot / 2:
        return value, math.nan, math.nan, f"bootstrap, {n} seeds: {ok.size} of {n_boot} resamples defined", per_seed
    lo, hi = np.percentile(ok, [50 * (1 - confidence), 50 * (1 + confidence)])
    return value, float(lo), float(hi), f"bootstrap over {n} seeds ({n_boot} resamples)", per_seed


def workbook_values(st: Studies) -> dict:
    """This workbook's value for every id of ``thesis_values.csv``.

    Returns {id: (value, how)} for the model rows and {id: (value, how, low, high, method)} for the
    road rows (the 95 % interval over the seed ensemble).
    """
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
    gap = (st.sine_disc_voltage["acc_trans"] / st.sine_conv["acc_trans"] - 1.0).abs()[band]
    out["em_vs_conv_gap"] = (float(gap.max()), f"max over 7-11 Hz, at {gap.idxmax():g} Hz")
    gap_all = (st.sine_disc_voltage["acc_trans"] / st.sine_conv["acc_trans"] - 1.0).abs()
    out["em_vs_conv_gap_all"] = (float(gap_all.max()), f"max over 0.5-15 Hz, at {gap_all.idxmax():g} Hz")
    for key, (fn, how, linear) in _road_stats(st).items():
        value, lo, hi, method, _ = ensemble_interval(st, fn, linear)
        out[key] = (value, how, lo, hi, method)
    return out


def comparison_table(st: Studies | None = None) -> pd.DataFrame:
    """Thesis vs workbook: one row per quoted number.

    Columns: ``section, quantity, condition, unit, kind, thesis_value, thesis_low, thesis_high,
    workbook_value, rel_diff`` (workbook / thesis - 1), ``ci95_low, ci95_high`` (road rows: the 95 %
    interval over the seed ensemble), ``interval`` (how it was obtained), ``in_range`` (for quoted
    ranges: the workbook value lies in it), ``agrees`` and ``verdict`` (within 10 % of the thesis, or
    the thesis value inside the interval, or the value inside a quoted range), ``road`` (which roads
    a road row uses) and ``how``.
    """
    st = st or Studies()
    cached = st.__dict__.get("_comparison")
    if cached is not None:  # the bootstrap takes ~10 s; a Studies object computes its table once
        return cached.copy()
    tv = thesis_values()
    vals = workbook_values(st)
    missing = set(tv.index) - set(vals)
    if missing:
        raise KeyError(f"no workbook value for thesis ids {sorted(missing)}")
    df = tv.copy()
    df["workbook_value"] = [vals[i][0] for i in df.index]
    df["how"] = [vals[i][1] for i in df.index]
    df["ci95_low"] = [vals[i][2] if len(vals[i]) > 2 else math.nan for i in df.index]
    df["ci95_high"] = [vals[i][3] if len(vals[i]) > 2 else math.nan for i in df.index]
    df["interval"] = [vals[i][4] if len(vals[i]) > 2 else "" for i in df.index]
    df["road"] = [st.road_label if len(vals[i]) > 2 else "" for i in df.index]
    df["rel_diff"] = df["workbook_value"] / df["thesis_value"] - 1.0
    has_range = df["thesis_low"].notna() & df["thesis_high"].notna()
    df["in_range"] = np.where(has_range, (df["workbook_value"] >= df["thesis_low"]) & (df["workbook_value"] <= df["thesis_high"]), np.nan)
    shape = getattr(st, "shape_studies", ())
    df["shape_low"], df["shape_high"] = _shape_range(df, st, shape)
    df["shape_roads"] = np.where(df["shape_low"].notna(), ", ".join(
        [STAND_INS[st.stand_in][1]] + [STAND_INS[o.stand_in][1] for o in shape]), "")
    df["agrees"], df["verdict"] = zip(*[_verdict(r) for _, r in df.iterrows()])
    cols = ["section", "quantity", "condition", "unit", "kind", "thesis_value", "thesis_low", "thesis_high",
            "workbook_value", "rel_diff", "ci95_low", "ci95_high", "interval", "in_range", "shape_low", "shape_high",
            "shape_roads", "agrees", "verdict", "road", "how", "note"]
    st._comparison = df[cols]
    return st._comparison.copy()


#: the kinds of row that have a road-shape range: the road rows, and the calibration rows (each road of the range
#: meets them, to its own residual; the range says how closely the roads the calibration allows come)
SHAPE_KINDS = ("road", "calibration")


def calibration_values(stand_in: str) -> dict:
    """The four calibration numbers on a stand-in, as its fit stored them: {id: ensemble mean}.

    The same runs as a :class:`Studies` of that road would make (the calibration rows of the default
    road equal them to round-off, tested); the band-level road stores its log-residuals.
    """
    fit = city_road_fit(check_stand_in(stand_in))
    if stand_in == "band_level":
        ids = [t["id"] for t in city_road_fit(DEFAULT_STAND_IN)["targets"]]
        goal = [t["thesis_value"] for t in city_road_fit(DEFAULT_STAND_IN)["targets"]]
        return {i: g * math.exp(r) for i, g, r in zip(ids, goal, fit["band_feasibility"]["log_residuals"])}
    return {t["id"]: t["ensemble_mean"] for t in fit.get("targets", [])}  # the single-slope fit stores none


def road_values(st: Studies) -> pd.Series:
    """The road and calibration statistics of ``st`` that its runs allow, as ensemble means (one per id).

    What ``workbook_value`` is on the default road, on any road: the road-shape ranges are the spread of
    this over the roads that meet the calibration (``studies().shape_studies``). A calibration number
    its runs leave out (a trimmed damper list) is the one its fit stored (:func:`calibration_values`).
    """
    n = len(st.seeds)
    mean = _Weighted(st, np.full(n, 1.0 / n))
    out = {}
    for k, (fn, _how, _lin) in _road_stats(st).items():
        try:
            out[k] = float(fn(mean))
        except (KeyError, ParameterError):  # a run this study left out: a trimmed damper list (curve() names
            continue                         # what the sweep has), no car run (an empty series)
    for k, v in calibration_values(st.stand_in).items():
        out.setdefault(k, float(v))
    return pd.Series(out, name=st.road_label)


def _shape_range(df: pd.DataFrame, st: Studies, shape) -> tuple[list, list]:
    """(low, high) of each road and calibration row over this study's road and the ``shape`` studies' roads.

    Each road's value is its ensemble mean (as ``workbook_value``); rows of other kinds, and every row
    when there is no other road, get NaN.
    """
    others = []
    for o in shape:
        vals = road_values(o)
        others.append({k: v for k, v in vals.items() if k in df.index and df.at[k, "kind"] in SHAPE_KINDS})
    lows, highs = [], []
    for i in df.index:
        vals = [df.at[i, "workbook_value"]] + [o[i] for o in others if i in o]
        vals = [float(v) for v in vals if pd.notna(v)]
        if not others or df.at[i, "kind"] not in SHAPE_KINDS or not vals:
            lows.append(math.nan)
            highs.append(math.nan)
        else:
            lows.append(min(vals))
            highs.append(max(vals))
    return lows, highs


AGREE_REL = 0.10  # a row agrees when the workbook is within 10 % of the thesis (or see _verdict)

#: what each row that differs is known to differ by: a cause a notebook cell tests, or what is not established
CAUSES = {
    "em_vs_conv_gap": "the feasible controller reproduces the conventional damper exactly (03); neither the as-printed "
                      "reading nor the coil's inductance gives the thesis's 1-2 % near wheel hop only, nor does any "
                      "of the quantities of Figs. 3.2-3.4 under either policy (03, tested): cause not established",
    "em_vs_conv_gap_all": "the voltage-switched circuit's infeasible band at the body mode, a physical limit of that "
                          "circuit (03, tested)",
    "rc_ohm": "Table 2.4 is not self-consistent: the stated length, area and resistivity give this Rc (erratum E10)",
    "wire_length_m": "Table 2.4 is not self-consistent: the turns that fill the coil give this length (erratum E10)",
    "rms_acc_city_10": "a calibration target: the two-slope family's converged optimum misses it (02)",
    "rms_acc_city_80": "a calibration target: the two-slope family's converged optimum misses it (02)",
    "pog_offroad_40": "a calibration target: the two-slope family's converged optimum misses it (02)",
    "pog_city_70": "a calibration target: the two-slope family's converged optimum misses it (02)",
    "sym_rms_acc_crossover_offroad_kmh": (
        "set by the road's PSD shape, which the calibration leaves free: the two-slope road gives none up to 120 km/h "
        "(the symmetric damper 5-8 % lower throughout), the bumpy road none, the band-level road a window from "
        "31.5 km/h (03, tested)"),
}
for _k in ("lit_damper_power_high_w", "lit_car_power_poor_road_w", "lit_common_damper_power_w"):
    CAUSES[_k] = ("the thesis's roads are rougher than the literature's: this car on the same road scaled down in PSD "
                  "(ISO 8608 class B-C) gives the literature's value (05, tested); which roads and cars the literature "
                  "measured: not established")
for _k in ("sym_city", "asym_city", "asym_offroad", "sym_offroad"):
    CAUSES[f"eff_peak_{_k}"] = ("with this circuit and a Gaussian Zdot an interior peak has the bound's value, "
                                "several times the thesis's (04, tested); bumps and potholes at the same PSD lower "
                                "it by up to 45 %, not to the thesis's (04, tested); what gave the thesis its level: "
                                "cause not established")
    CAUSES[f"eff_peak_{_k}_kmh"] = ("the efficiency falls with speed on every road here, Gaussian or bumpy, as the "
                                    "Gaussian bound predicts (04, tested); only single realisations with few bumps "
                                    "peak inside the range (04, tested); what gave the thesis an interior peak: cause "
                                    "not established")


def _verdict(r) -> tuple[bool, str]:
    """(agrees, why) for one comparison row: "agrees", "within the road-shape range" or "differs" with its cause."""
    cause = CAUSES.get(r.name, "cause not established")
    if pd.isna(r.workbook_value):
        return False, f"differs: no value (the event does not occur); {cause}"
    inside = pd.notna(r.ci95_low) and r.ci95_low <= r.thesis_value <= r.ci95_high
    if abs(r.rel_diff) <= AGREE_REL:
        return True, "agrees: within 10 %"
    if inside:
        return True, "agrees: thesis value inside the 95 % interval"
    if r.in_range == 1.0:
        return True, "agrees: inside the quoted range"
    if pd.notna(r.shape_low) and r.shape_low <= r.thesis_value <= r.shape_high:
        return False, f"within the road-shape range ({r.shape_low:.4g}-{r.shape_high:.4g} over {r.shape_roads})"
    return False, f"differs by {100 * r.rel_diff:+.0f} %: {cause}"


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
        raise ParameterError(f"chapter = {chapter!r}: must be one of {tuple(CHAPTER_SECTIONS)}")
    sec = table["section"].astype(str)
    keep = np.zeros(len(table), bool)
    for prefix in CHAPTER_SECTIONS[chapter]:
        keep |= sec.str.startswith(prefix).to_numpy()
    return table[keep]


def format_table(tab: pd.DataFrame) -> str:
    """Plain-text rendering of the comparison table, one row per quoted number, and the count that agree."""
    def fmt(x):
        if pd.isna(x):
            return "n/a"
        return f"{x:.4g}"

    lines = [f"{'id':34s} {'kind':11s} {'unit':6s} {'thesis':>10s} {'workbook':>10s} {'rel diff':>9s}  {'verdict':8s} "
             "condition"]
    for i, r in tab.iterrows():
        th = fmt(r.thesis_value)
        if pd.notna(r.thesis_low):
            th = f"{fmt(r.thesis_low)}-{fmt(r.thesis_high)}"
        rd = "n/a" if pd.isna(r.rel_diff) else f"{100 * r.rel_diff:+.1f}%"
        verdict = str(r.verdict).split(":")[0].split(" by ")[0].split(" the road-shape")[0]
        lines.append(f"{i:34s} {r.kind:11s} {str(r.unit):6s} {th:>10s} {fmt(r.workbook_value):>10s} {rd:>9s}  "
                     f"{verdict:8s} {r.condition}")
    within = int(tab["verdict"].str.startswith("within the road-shape range").sum())
    lines.append(f"{int(tab['agrees'].sum())} of {len(tab)} rows agree; {within} more within their road-shape range "
                 "(the verdict column of thesis_comparison.csv gives each row's reason)")
    return "\n".join(lines)
