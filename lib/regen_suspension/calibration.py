"""Calibration of the city-road stand-in (replaces the thesis's Figure 2.10).

The measured Cote-des-Neiges PSD of Figure 2.10 is not available. The
stand-in is a random road whose PSD is fitted to the numbers of the thesis
that depend on the road and on nothing else of the model:

* RMS sprung acceleration of the conventional damper (2.2.1) on the city road,
  0.35 m/s^2 at 10 km/h and 1.45 m/s^2 at 80 km/h (section 3.2.3);
* RMS generator power POG of the (2.4.24) damper, 117 W on the off-road at
  40 km/h and 120 W on the city road at 70 km/h (section 4.3). The default
  controller makes the force track (2.4.24), so POG = POD = F* Zdot depends on
  the road and the target law only, not on k or the circuit.

The PSD family is two power laws with a break (``RandomRoad`` with
``break_cpm``): four parameters, Gd(n0), w below the break, w2 above it and
the break n_b, for four numbers. The off-road is the city road x 1.5 in PSD,
the thesis's own construction. One realisation is one sample, so the fit is
to the *mean over an ensemble* of road seeds (:data:`ENSEMBLE_SEEDS`); common
random numbers (the same seeds at every trial) keep the objective smooth.

How well the four numbers fix the four parameters is reported with the fit:
the Jacobian of the log-targets, its singular values and condition number,
the parameters' standard errors propagated from the targets' quoted precision
and the ensemble's own noise, their correlations, and a profile of the misfit
over the break frequency (the other three refitted at each n_b).

Every other number of the comparison is then out of sample.

Run ``python -m regen_suspension.calibration`` to re-derive
``data/city_road_standin.json`` (a few minutes on two cores).
"""
from __future__ import annotations

import json
import math
import sys
from datetime import date

import numpy as np
from scipy import optimize, stats

from .dampers import conventional, regenerative
from .metrics import road_metrics
from dataclasses import dataclass

from .roads import RandomRoad, STAND_INS, data_dir, iso8608_class_of
from .simulation import prepare_case, run_many

#: (id, road, damper, speed km/h, metric, thesis value, quoted precision as +- half a unit of the last digit)
TARGETS = (
    ("rms_acc_city_10", "city", "conventional", 10.0, "rms_acc_mps2", 0.35, 0.005),
    ("rms_acc_city_80", "city", "conventional", 80.0, "rms_acc_mps2", 1.45, 0.005),
    ("pog_offroad_40", "offroad", "continuous_asymmetric", 40.0, "rms_pog_w", 117.0, 0.5),
    ("pog_city_70", "city", "continuous_asymmetric", 70.0, "rms_pog_w", 120.0, 0.5),
)
ENSEMBLE_SEEDS = tuple(range(2008, 2016))  # 8 road realisations; 2008 is the seed of the notebooks' figures
LENGTH_M = 1000.0  # about the length of the surveyed street section
BAND_CPM = (0.01, 10.0)
OFFROAD_FACTOR = 1.5  # thesis section 2.5
PARAMS = ("log_gd_n0", "waviness", "waviness_high", "log_break_cpm")
#: start of the search: the optimum of a longer run (40 evaluations from log 3.4e-4, 2.4, 1.8, log 0.3), which
#: ended on the bound w = 1 with the same residuals; a fresh fit from here converges in a few evaluations
START = (-7.7683, 1.0, 2.8583, -1.7548)
BOUNDS = ([math.log(1e-6), 1.0, 0.5, math.log(0.03)], [math.log(1e-2), 4.0, 4.0, math.log(3.0)])


def road_of(theta, seed: int, road_factor: float = 1.0, length_m: float = LENGTH_M) -> RandomRoad:
    """The two-slope road of parameter vector ``theta`` (:data:`PARAMS`)."""
    return RandomRoad(gd_n0_m3=math.exp(theta[0]), waviness=float(theta[1]), waviness_high=float(theta[2]),
                      break_cpm=math.exp(theta[3]), road_factor=road_factor, length_m=length_m, seed=int(seed),
                      n_min_cpm=BAND_CPM[0], n_max_cpm=BAND_CPM[1], label="calibration")


def ensemble_targets(make_road, seeds=ENSEMBLE_SEEDS) -> np.ndarray:
    """The four target metrics per seed, array (len(seeds), 4); ``make_road(seed, road_factor)`` builds each road."""
    dampers = {"conventional": conventional(), "continuous_asymmetric": regenerative("continuous_asymmetric")}
    cases = []
    for s in seeds:
        for _, road, dname, speed, _, _, _ in TARGETS:
            r = make_road(int(s), OFFROAD_FACTOR if road == "offroad" else 1.0)
            cases.append(prepare_case(r, dampers[dname], speed, None, record_dt_s=1e-3))
    df = run_many(cases, lambda run: road_metrics(run, 2.0, energy=True), errors="raise")
    cols = [t[4] for t in TARGETS]
    vals = np.array([df.iloc[q][cols[q % len(TARGETS)]] for q in range(len(cases))], float)
    return vals.reshape(len(seeds), len(TARGETS))


def target_values(theta, seeds=ENSEMBLE_SEEDS, length_m: float = LENGTH_M) -> np.ndarray:
    """The four target metrics of road ``theta`` for each seed: array (len(seeds), 4)."""
    return ensemble_targets(lambda sd, factor: road_of(theta, sd, factor, length_m), seeds)


def log_residuals(theta, seeds=ENSEMBLE_SEEDS) -> np.ndarray:
    """log(ensemble mean / thesis value) of the four targets."""
    v = target_values(theta, seeds).mean(axis=0)
    return np.log(v / np.array([t[5] for t in TARGETS]))


def _fit(theta0, free, seeds, verbose, max_nfev=40):
    """Least squares over the parameters flagged in ``free``, the others held at theta0."""
    theta0 = np.asarray(theta0, float)
    idx = np.flatnonzero(free)

    def resid(x):
        th = theta0.copy()
        th[idx] = x
        r = log_residuals(th, seeds)
        if verbose:
            print("  " + " ".join(f"{p}={v:+.4f}" for p, v in zip(PARAMS, th)) + "  log-residuals "
                  + " ".join(f"{q:+.2e}" for q in r), flush=True)
        return r

    lo, hi = np.array(BOUNDS[0])[idx], np.array(BOUNDS[1])[idx]
    sol = optimize.least_squares(resid, np.clip(theta0[idx], lo + 1e-9, hi - 1e-9), bounds=(lo, hi),
                                 x_scale=1.0, diff_step=1e-3, xtol=1e-6, ftol=1e-8, gtol=1e-8, max_nfev=max_nfev)
    th = theta0.copy()
    th[idx] = sol.x
    return th, sol


def identifiability(theta, per_seed: np.ndarray, seeds=ENSEMBLE_SEEDS, step: float = 1e-2) -> dict:
    """Jacobian of the log-targets at ``theta``, its conditioning, and the parameters' standard errors.

    The standard errors propagate two uncertainties of the targets through J^-1: the thesis's quoted
    precision (+- half a unit of its last digit, as a uniform error: sigma = half-unit / sqrt(3)) and
    the standard error of the ensemble mean (seed-to-seed scatter / sqrt(n)).
    """
    theta = np.asarray(theta, float)
    jac = np.empty((len(TARGETS), len(PARAMS)))
    for q in range(len(PARAMS)):
        up, dn = theta.copy(), theta.copy()
        up[q] += step
        dn[q] -= step
        jac[:, q] = (log_residuals(up, seeds) - log_residuals(dn, seeds)) / (2 * step)
    sv = np.linalg.svd(jac, compute_uv=False)
    mean = per_seed.mean(axis=0)
    sig_quoted = np.array([t[6] / t[5] for t in TARGETS]) / math.sqrt(3.0)
    sig_ens = per_seed.std(axis=0, ddof=1) / math.sqrt(per_seed.shape[0]) / mean
    sig = np.sqrt(sig_quoted**2 + sig_ens**2)
    jinv = np.linalg.inv(jac)
    cov = jinv @ np.diag(sig**2) @ jinv.T
    se = np.sqrt(np.diag(cov))
    corr = cov / np.outer(se, se)
    return {"jacobian_dlog_target_dparam": jac.tolist(), "rows": [t[0] for t in TARGETS], "columns": list(PARAMS),
            "singular_values": sv.tolist(), "condition_number": float(sv[0] / sv[-1]),
            "target_log_sigma_quoted": sig_quoted.tolist(), "target_log_sigma_ensemble": sig_ens.tolist(),
            "param_std_error": dict(zip(PARAMS, se.tolist())), "param_correlation": corr.tolist()}


def break_profile(theta, grid_cpm=(0.06, 0.25, 0.5, 1.0), seeds=ENSEMBLE_SEEDS, verbose=False) -> list:
    """Misfit with the break held at each n_b of ``grid_cpm`` and the other three parameters refitted.

    Returns rows ``{break_cpm, rms_log_misfit, max_abs_log_misfit, gd_n0_m3, waviness, waviness_high}``.
    A flat profile near zero would mean the four numbers do not fix the break.
    """
    rows = []
    free = np.array([True, True, True, False])
    for nb in grid_cpm:
        th0 = np.asarray(theta, float).copy()
        th0[3] = math.log(nb)
        th, sol = _fit(th0, free, seeds, verbose, max_nfev=15)
        r = sol.fun
        rows.append({"break_cpm": nb, "rms_log_misfit": float(np.sqrt(np.mean(r**2))),
                     "max_abs_log_misfit": float(np.max(np.abs(r))), "gd_n0_m3": math.exp(th[0]),
                     "waviness": float(th[1]), "waviness_high": float(th[2])})
    return rows


def interval95(per_seed: np.ndarray):
    """Mean and Student-t 95 % confidence interval of the ensemble mean, per column."""
    n = per_seed.shape[0]
    m = per_seed.mean(axis=0)
    h = stats.t.ppf(0.975, n - 1) * per_seed.std(axis=0, ddof=1) / math.sqrt(n)
    return m, m - h, m + h


def fit(seeds=ENSEMBLE_SEEDS, verbose: bool = False, profile: bool = True, max_nfev: int = 40) -> dict:
    """Fit the two-slope stand-in to :data:`TARGETS` (ensemble mean over ``seeds``). Returns the stored record."""
    theta, sol = _fit(np.array(START), np.ones(len(PARAMS), bool), seeds, verbose, max_nfev=max_nfev)
    per_seed = target_values(theta, seeds)
    mean, lo, hi = interval95(per_seed)
    rec = {
        "description": "Two-slope stand-in for the thesis's city road (Cote-des-Neiges, Figure 2.10). NOT measured "
                       "data: a random road with Gd(n) = Gd(n0) (n/n0)^-w below the break n_b and "
                       "Gd(n_b) (n/n_b)^-w2 above it, n0 = 0.1 cycles/m. Gd(n0), w, w2 and n_b were fitted so "
                       "that the mean over the ensemble seeds meets the four circuit-independent numbers of "
                       "the thesis (sections 3.2.3 and 4.3).",
        "gd_n0_m3": math.exp(theta[0]),
        "waviness": float(theta[1]),
        "waviness_high": float(theta[2]),
        "break_cpm": math.exp(theta[3]),
        "n0_cpm": 0.1,
        "n_min_cpm": BAND_CPM[0],
        "n_max_cpm": BAND_CPM[1],
        "length_m": LENGTH_M,
        "seed": int(seeds[0]),
        "ensemble_seeds": [int(s) for s in seeds],
        "iso8608_class": iso8608_class_of(math.exp(theta[0])),
        "targets": [{"id": t[0], "road": t[1], "damper": t[2], "speed_kmh": t[3], "metric": t[4],
                     "thesis_value": t[5], "quoted_precision": t[6], "ensemble_mean": float(mean[q]),
                     "ci95_low": float(lo[q]), "ci95_high": float(hi[q]),
                     "log_residual": float(math.log(mean[q] / t[5])),
                     "per_seed": per_seed[:, q].tolist()} for q, t in enumerate(TARGETS)],
        "optimizer": {"method": "scipy.optimize.least_squares (trf) on log(ensemble mean / target)",
                      "nfev": int(sol.nfev), "status": int(sol.status), "message": str(sol.message),
                      "cost": float(sol.cost)},
        "identifiability": identifiability(theta, per_seed, seeds),
        "method": "conventional damper (2.2.1) and the (2.4.24) damper with the feasible controller, thesis "
                  "vehicle, 1000 m of road at each speed, metrics after a 2 s settle, recorded at 1 ms; "
                  "python -m regen_suspension.calibration",
        "derived_on": date.today().isoformat(),
    }
    if profile:
        rec["break_profile"] = break_profile(theta, seeds=seeds, verbose=verbose)
    return rec


#: octave-like bands of the free-form feasibility check, cycles/m
BAND_EDGES_CPM = (0.01, 0.02, 0.05, 0.1, 0.2, 0.5, 1.0, 2.0, 5.0, 10.0)


@dataclass(frozen=True)
class BandLevelRoad(RandomRoad):
    """A diagnostic road: the single-power-law PSD multiplied by ``levels[b]`` in band b of ``edges``.

    Not a stand-in: with one free level per band it can take almost any shape, which is what the
    feasibility check needs (can *any* PSD meet the four numbers?).
    """

    edges: tuple = BAND_EDGES_CPM
    levels: tuple = (1.0,) * (len(BAND_EDGES_CPM) - 1)

    def psd(self, n_cpm):
        n = np.asarray(n_cpm, float)
        m = np.zeros(np.shape(n))
        for b, lv in enumerate(self.levels):
            m = np.where((n >= self.edges[b]) & (n < self.edges[b + 1]), lv, m)
        return super().psd(n) * m

    def band_integral(self, lo_cpm, hi_cpm):
        lo, hi = np.asarray(lo_cpm, float), np.asarray(hi_cpm, float)
        total = 0.0
        for b, lv in enumerate(self.levels):
            a, c = self.edges[b], self.edges[b + 1]
            total = total + lv * super().band_integral(np.clip(lo, a, c), np.clip(hi, a, c))
        return total


def _band_targets(log_levels, seeds, base: dict) -> np.ndarray:
    levels = tuple(float(math.exp(x)) for x in log_levels)
    return ensemble_targets(lambda sd, factor: BandLevelRoad(
        gd_n0_m3=base["gd_n0_m3"], waviness=base["waviness"], length_m=LENGTH_M, seed=sd, road_factor=factor,
        levels=levels), seeds).mean(axis=0)


def band_feasibility(seeds=ENSEMBLE_SEEDS, verbose: bool = False, max_nfev: int = 12) -> dict:
    """Can a PSD of *any* shape meet the four numbers? A free level in each band of :data:`BAND_EDGES_CPM`.

    Starts from the single-slope stand-in (all levels 1) and minimises the log-misfit of the four
    ensemble means over the nine log-levels (bounded to a factor 1000 either way). Nine unknowns for
    four numbers: a solution, if one exists, is far from unique; the result says whether the misfit
    can be driven to zero, and with which band levels (the minimum-change solution from the start).
    """
    with open(data_dir() / STAND_INS["single_slope"][0]) as fh:
        base = json.load(fh)
    goal = np.log([t[5] for t in TARGETS])
    nb = len(BAND_EDGES_CPM) - 1

    def resid(x):
        r = np.log(_band_targets(x, seeds, base)) - goal
        if verbose:
            print("  levels " + " ".join(f"{math.exp(v):.3g}" for v in x) + "  log-residuals "
                  + " ".join(f"{q:+.2e}" for q in r), flush=True)
        return r

    sol = optimize.least_squares(resid, np.zeros(nb), bounds=(np.full(nb, -math.log(1e3)), np.full(nb, math.log(1e3))),
                                 diff_step=1e-2, xtol=1e-6, ftol=1e-8, max_nfev=max_nfev)
    return {"band_edges_cpm": list(BAND_EDGES_CPM), "levels": np.exp(sol.x).tolist(),
            "log_residuals": sol.fun.tolist(), "rms_log_residual": float(np.sqrt(np.mean(sol.fun**2))),
            "nfev": int(sol.nfev), "message": str(sol.message),
            "start_log_residuals": (np.log(_band_targets(np.zeros(nb), seeds, base)) - goal).tolist()}


def single_slope_on_ensemble(seeds=ENSEMBLE_SEEDS) -> list:
    """The four targets on the single-slope stand-in, as ensemble means (for the before/after report)."""
    with open(data_dir() / STAND_INS["single_slope"][0]) as fh:
        old = json.load(fh)
    vals = ensemble_targets(lambda sd, factor: RandomRoad(gd_n0_m3=old["gd_n0_m3"], waviness=old["waviness"],
                                                          length_m=LENGTH_M, seed=sd, road_factor=factor), seeds)
    m, lo, hi = interval95(vals)
    return [{"id": t[0], "thesis_value": t[5], "ensemble_mean": float(m[q]), "ci95_low": float(lo[q]),
             "ci95_high": float(hi[q])} for q, t in enumerate(TARGETS)]


def main(argv=None) -> None:
    args = sys.argv[1:] if argv is None else argv
    rec = fit(verbose=True, profile="--no-profile" not in args, max_nfev=3 if "--quick" in args else 40)
    rec["single_slope_on_ensemble"] = single_slope_on_ensemble()
    if "--no-bands" not in args:
        rec["band_feasibility"] = band_feasibility(verbose=True)
    path = data_dir() / STAND_INS["two_slope"][0]
    path.write_text(json.dumps(rec, indent=2) + "\n")
    print(f"wrote {path}: Gd(n0) = {rec['gd_n0_m3']:.4e} m^3 (ISO 8608 class {rec['iso8608_class']}), "
          f"w = {rec['waviness']:.4f}, w2 = {rec['waviness_high']:.4f}, n_b = {rec['break_cpm']:.4f} cycles/m; "
          f"condition number {rec['identifiability']['condition_number']:.3g}")


if __name__ == "__main__":
    main()
