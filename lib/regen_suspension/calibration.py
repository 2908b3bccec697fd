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

The fit is a global search (:func:`search`): least squares from :data:`N_STARTS` Latin-hypercube
starts over w, w2 and n_b, the best end points continued until the optimiser's own tolerances
stop it. Its status, the first-order optimality at the optimum (:func:`projected_gradient`) and
what each active bound costs (:func:`bound_checks`) are stored with it; a search that does not
converge leaves the stored fit untouched.

How well the four numbers fix the four parameters is reported with the fit:
the Jacobian of the log-targets, its singular values and condition number,
the parameters' standard errors propagated from the targets' quoted precision
and the ensemble's own noise, their correlations, and a profile of the misfit
over the break frequency (the other three refitted at each n_b).

Every other number of the comparison is then out of sample.

Run ``python -m regen_suspension.calibration`` to re-derive
``data/city_road_standin.json`` (about half an hour on two cores; ``--no-bands`` keeps the stored
band-level check, ``--no-profile`` skips the break profile).
"""
from __future__ import annotations

import json
import math
import sys
from dataclasses import dataclass
from datetime import date

import numpy as np
from scipy import optimize, stats

from .dampers import conventional, regenerative
from .metrics import road_metrics
from .paths import runs_dir, write_atomic
from .roads import (BAND_EDGES_CPM, BUMPS, BandLevelRoad, BumpyRoad, RandomRoad, STAND_INS, city_road_fit, data_dir,
                    iso8608_class_of)
from .simulation import SimulationError, prepare_case, run_many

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
#: the search box, each bound physical (:data:`BOUNDS_WHY`); a bound active at the stored optimum is explained by
#: :func:`bound_checks` (tested)
BOUNDS = ([math.log(1e-6), 0.05, 0.5, math.log(0.02)], [math.log(1e-2), 5.0, 6.0, math.log(5.0)])
BOUNDS_WHY = {
    "log_gd_n0": "Gd(n0) from 1e-6 m^3 (smoother than ISO 8608 class A) to 1e-2 m^3 (rougher than class H)",
    "waviness": "w from 0.05 (a nearly flat PSD at long wavelengths, which a road may have) to 5 (steeper than any "
                "published road fit)",
    "waviness_high": "w2 from 0.5 to 6: the slopes of measured road PSDs lie between about 1.7 and 3.3 (w = 2 for "
                     "ISO 8608's standard road); 6 allows nearly twice the steepest. Beyond it the family turns "
                     "into a road with no content above the break, which no measured road is (bound_checks: what "
                     "lifting it would gain)",
    "log_break_cpm": "n_b from 0.02 to 5 cycles/m: inside the 0.01-10 cycles/m band, so each slope spans at least "
                     "a factor 2 of it",
}
#: the global search: a Latin hypercube over (w, w2, log n_b) in the box, Gd(n0) started at one value and matched
#: to the data (every target grows with it); each start explored, the best end points refined to convergence
N_STARTS = 8
START_SEED = 2008
START_GD_N0 = 3e-4  # m^3: ISO 8608 class C, where every earlier fit lay
STAGE1_NFEV = 6  # least-squares steps of each start's exploration (each step: 1 + 4 evaluations, about 2.5 s each)
N_REFINED = 2  # the best stage-1 end points continued to convergence
MAX_NFEV = 40  # steps allowed to converge (the stored refinements' counts are in optimizer.starts)
#: a start is converged when least_squares stops on one of its tolerances (status 1-4, not 0 = evaluation limit)
#: and its projected gradient cosine (:func:`projected_gradient`) is below this
GRADIENT_COSINE_TOL = 1e-3
#: scipy's box-constrained dogleg: the search's optimum lies on the w2 bound, along which "trf" (its reflective
#: default) crept for tens of steps; "dogbox" drops the bound's direction and converges on the others
METHOD = "dogbox"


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


#: the log-residual of a trial road on which a case diverges: a wall the trust region steps back from
FAILED_RESIDUAL = 10.0


def _resid_fn(theta0, idx, seeds, verbose, trace):
    """The log-residuals as a function of the free parameters ``idx``, the others held at theta0.

    Appends 1 to ``trace`` per call (and a 0 before it for a call whose road made a case diverge).
    """

    def resid(x):
        th = np.array(theta0, float)
        th[idx] = x
        try:
            r = log_residuals(th, seeds)
        except SimulationError:  # a road so rough the quarter car leaves every bound: the worst of fits
            r = np.full(len(TARGETS), FAILED_RESIDUAL)
            trace.append(0)
        trace.append(1)
        if verbose:
            print("  " + " ".join(f"{p}={v:+.4f}" for p, v in zip(PARAMS, th)) + "  log-residuals "
                  + " ".join(f"{q:+.2e}" for q in r), flush=True)
        return r

    return resid


def _fit(theta0, free, seeds, verbose, max_nfev=MAX_NFEV):
    """Least squares over the parameters flagged in ``free``, the others held at theta0.

    Returns ``(theta, sol, evaluations)``; ``evaluations`` counts every objective call, the
    finite-difference Jacobians' included (``sol.nfev`` does not).
    """
    theta0 = np.asarray(theta0, float)
    idx = np.flatnonzero(free)
    trace = []
    lo, hi = np.array(BOUNDS[0])[idx], np.array(BOUNDS[1])[idx]
    sol = optimize.least_squares(_resid_fn(theta0, idx, seeds, verbose, trace),
                                 np.clip(theta0[idx], lo + 1e-6, hi - 1e-6), bounds=(lo, hi), method=METHOD,
                                 x_scale=1.0, diff_step=1e-3, xtol=1e-6, ftol=1e-8, gtol=1e-8, max_nfev=max_nfev)
    th = theta0.copy()
    th[idx] = sol.x
    return th, sol, trace.count(1)


def projected_gradient(jac, resid, theta, free=None, bounds=BOUNDS, names=PARAMS) -> dict:
    """First-order optimality of a bounded least-squares point.

    The gradient of half the squared misfit is g = J^T r. A component whose parameter sits on a
    bound (within 1e-6) and whose gradient pushes it further out is dropped (the bound holds it
    there); the rest must vanish at an optimum. ``cosine`` is the scale-free measure, per parameter,
    |J_j . r| / (|J_j| |r|): the cosine between the residual and that parameter's direction.
    """
    jac, resid, theta = np.asarray(jac, float), np.asarray(resid, float), np.asarray(theta, float)
    idx = np.arange(theta.size) if free is None else np.flatnonzero(free)
    lo, hi = np.array(bounds[0])[idx], np.array(bounds[1])[idx]
    x = theta[idx]
    g = jac.T @ resid
    at_lo, at_hi = x <= lo + 1e-6, x >= hi - 1e-6
    held = (at_lo & (g > 0)) | (at_hi & (g < 0))
    gp = np.where(held, 0.0, g)
    norm = np.linalg.norm(jac, axis=0) * max(np.linalg.norm(resid), 1e-300)
    cos = np.abs(gp) / np.where(norm > 0, norm, 1.0)
    return {"gradient": g.tolist(), "projected_gradient": gp.tolist(), "cosine": cos.tolist(),
            "max_cosine": float(cos.max()), "active_bounds": [names[i] + (" lower" if at_lo[q] else " upper")
                                                              for q, i in enumerate(idx) if at_lo[q] or at_hi[q]]}


def _start_points(n=N_STARTS, seed=START_SEED) -> np.ndarray:
    """``n`` starts of the global search: Latin hypercube over (w, w2, log n_b) inside the box."""
    lo, hi = np.array(BOUNDS[0][1:]), np.array(BOUNDS[1][1:])
    pad = 0.05 * (hi - lo)  # starts off the bounds, so the first Jacobian is two-sided
    u = stats.qmc.LatinHypercube(d=3, seed=seed).random(n)
    pts = lo + pad + u * (hi - lo - 2 * pad)
    return np.column_stack([np.full(n, math.log(START_GD_N0)), pts])


#: d log(target) / d log Gd(n0) of a linear model: an RMS acceleration grows as sqrt(Gd), a mean power as Gd
LEVEL_SENSITIVITY = np.array([0.5 if t[4] == "rms_acc_mps2" else 1.0 for t in TARGETS])


def _level_matched(theta, seeds) -> np.ndarray:
    """``theta`` with Gd(n0) moved so the four log-residuals are least in the linear model's estimate.

    One evaluation; it puts every start of the search at a plausible level, so its few exploration
    steps go to the shape. The model is nonlinear (the damper laws, lift-off), so this is only a start.
    """
    try:
        r = log_residuals(theta, seeds)
    except SimulationError:  # the start's road is already too rough to run: start from it unmatched
        return np.array(theta, float)
    a = LEVEL_SENSITIVITY
    th = np.array(theta, float)
    th[0] = float(np.clip(th[0] - (a @ r) / (a @ a), BOUNDS[0][0] + 0.1, BOUNDS[1][0] - 0.1))
    return th


#: how far an active bound is moved to see what it costs (:func:`bound_checks`)
WIDENED = {"log_gd_n0": (math.log(1e-8), math.log(1.0)), "waviness": (0.01, 10.0), "waviness_high": (0.5, 12.0),
           "log_break_cpm": (math.log(0.011), math.log(9.0))}


def bound_checks(theta, active, seeds=ENSEMBLE_SEEDS, verbose: bool = False) -> list:
    """What each active bound costs: the fit continued from ``theta`` with that bound moved out.

    ``active``: names as :func:`projected_gradient` gives them (``"waviness_high upper"``). The
    bound is moved to :data:`WIDENED` and least squares resumes from the optimum (at most
    :data:`MAX_NFEV` steps). A small gain says the family, not the box, limits the fit.
    """
    rows = []
    for name in active:
        par, side = name.split()
        q = PARAMS.index(par)
        lo, hi = np.array(BOUNDS[0], float), np.array(BOUNDS[1], float)
        if side == "upper":
            hi[q] = WIDENED[par][1]
        else:
            lo[q] = WIDENED[par][0]
        trace = []
        idx = np.arange(len(PARAMS))
        sol = optimize.least_squares(_resid_fn(theta, idx, seeds, verbose, trace), np.asarray(theta, float),
                                     bounds=(lo, hi), method=METHOD, x_scale=1.0, diff_step=1e-3, xtol=1e-6, ftol=1e-8,
                                     gtol=1e-8, max_nfev=MAX_NFEV)
        rows.append({"bound": name, "moved_to": float(hi[q] if side == "upper" else lo[q]),
                     "end": dict(zip(PARAMS, sol.x.tolist())), "rms_log_misfit": float(np.sqrt(np.mean(sol.fun**2))),
                     "nfev": int(sol.nfev), "evaluations": trace.count(1), "status": int(sol.status),
                     "message": str(sol.message)})
    return rows


def explain_bounds(rec: dict) -> list:
    """Each active bound of a fit record with what lifting it gains (its :func:`bound_checks` row) and
    why it stays (:data:`BOUNDS_WHY`): rows ``{bound, rms_log_misfit_at_bound, rms_log_misfit_lifted,
    moved_to, lifted_end, kept_because}``."""
    at = rec["optimizer"]["rms_log_misfit"]
    out = []
    for c in rec["bound_checks"]:
        par = c["bound"].split()[0]
        out.append({"bound": c["bound"], "rms_log_misfit_at_bound": at, "rms_log_misfit_lifted": c["rms_log_misfit"],
                    "moved_to": c["moved_to"], "lifted_end": c["end"], "lifted_status": c["status"],
                    "kept_because": BOUNDS_WHY[par]})
    return out


def _converged(sol, pg) -> bool:
    return bool(sol.status > 0 and pg["max_cosine"] < GRADIENT_COSINE_TOL)


def _row(th0, th, sol, n_eval, free=None) -> dict:
    pg = projected_gradient(sol.jac, sol.fun, th, free)
    return {"start": dict(zip(PARAMS, np.asarray(th0).tolist())), "end": dict(zip(PARAMS, th.tolist())),
            "rms_log_misfit": float(np.sqrt(np.mean(sol.fun ** 2))), "log_residuals": sol.fun.tolist(),
            "nfev": int(sol.nfev), "evaluations": n_eval, "status": int(sol.status), "message": str(sol.message),
            "max_gradient_cosine": pg["max_cosine"], "active_bounds": pg["active_bounds"],
            "converged": _converged(sol, pg)}


def search(seeds=ENSEMBLE_SEEDS, verbose: bool = False, n_starts: int = N_STARTS, n_refined: int = N_REFINED):
    """The global search. Returns ``(theta, sol, evaluations, rows)`` of the best converged end point.

    Stage 1: least squares from each of :func:`_start_points`, at most :data:`STAGE1_NFEV` steps
    (an exploration: most stop at that limit, status 0, which their rows say). Stage 2: the
    ``n_refined`` best stage-1 end points continued to convergence (:data:`MAX_NFEV`). ``rows``
    has one entry per start, with its stage-2 result under ``"refined"`` where it has one.
    """
    rows, ends = [], []
    for q, th0 in enumerate(_start_points(n_starts)):
        if verbose:
            print(f"start {q}: " + " ".join(f"{p}={v:+.4f}" for p, v in zip(PARAMS, th0)), flush=True)
        th0 = _level_matched(th0, seeds)
        th, sol, n_eval = _fit(th0, np.ones(len(PARAMS), bool), seeds, verbose, STAGE1_NFEV)
        rows.append(_row(th0, th, sol, n_eval))
        ends.append(th)
    best = None
    for q in sorted(range(len(rows)), key=lambda q: rows[q]["rms_log_misfit"])[:n_refined]:
        if verbose:
            print(f"refining start {q}", flush=True)
        th, sol, n_eval = _fit(ends[q], np.ones(len(PARAMS), bool), seeds, verbose, MAX_NFEV)
        rows[q]["refined"] = _row(ends[q], th, sol, n_eval)
        key = (not rows[q]["refined"]["converged"], rows[q]["refined"]["rms_log_misfit"])
        if best is None or key < best[0]:
            best = (key, th, sol, n_eval, q)
    return best[1], best[2], best[3], rows, best[4]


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


BREAK_GRID_CPM = (0.05, 0.17, 0.4, 0.8, 2.0)  #: n_b of the break profile, cycles/m
#: steps allowed at each profile point (its status is stored with it): with 15 the point at 0.4 cycles/m stopped at
#: the limit; with 40 (the search's own) it converges in 24, its misfit 4e-7 below where it had stopped
PROFILE_NFEV = MAX_NFEV


def break_profile(theta, grid_cpm=BREAK_GRID_CPM, seeds=ENSEMBLE_SEEDS, verbose=False) -> list:
    """Misfit with the break held at each n_b of ``grid_cpm`` and the other three parameters refitted.

    Each refit starts from ``theta`` (the optimum) with the break moved. Returns rows
    ``{break_cpm, rms_log_misfit, max_abs_log_misfit, gd_n0_m3, waviness, waviness_high, nfev, status,
    converged, active_bounds}``. A flat profile would mean the four numbers do not fix the break.
    """
    rows = []
    free = np.array([True, True, True, False])
    for nb in grid_cpm:
        th0 = np.asarray(theta, float).copy()
        th0[3] = math.log(nb)
        th, sol, n_eval = _fit(th0, free, seeds, verbose, PROFILE_NFEV)
        r = sol.fun
        pg = projected_gradient(sol.jac, r, th, free)
        rows.append({"break_cpm": nb, "rms_log_misfit": float(np.sqrt(np.mean(r**2))),
                     "max_abs_log_misfit": float(np.max(np.abs(r))), "gd_n0_m3": math.exp(th[0]),
                     "waviness": float(th[1]), "waviness_high": float(th[2]), "nfev": int(sol.nfev),
                     "evaluations": n_eval, "status": int(sol.status), "converged": _converged(sol, pg),
                     "active_bounds": pg["active_bounds"]})
    return rows


def interval95(per_seed: np.ndarray):
    """Mean and Student-t 95 % confidence interval of the ensemble mean, per column."""
    n = per_seed.shape[0]
    m = per_seed.mean(axis=0)
    h = stats.t.ppf(0.975, n - 1) * per_seed.std(axis=0, ddof=1) / math.sqrt(n)
    return m, m - h, m + h


def fit(seeds=ENSEMBLE_SEEDS, verbose: bool = False, profile: bool = True, n_starts: int = N_STARTS) -> dict:
    """Fit the two-slope stand-in to :data:`TARGETS` (ensemble mean over ``seeds``). Returns the stored record.

    The global search (:func:`search`), the optimality at its best converged end point
    (:func:`projected_gradient`), the identifiability there and the break profile.
    """
    theta, sol, n_eval, starts, best = search(seeds, verbose, n_starts)
    pg = projected_gradient(sol.jac, sol.fun, theta)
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
        "optimizer": {"method": f"global search: scipy.optimize.least_squares ({METHOD}) on log(ensemble mean / target) "
                                f"from {n_starts} Latin-hypercube starts (seed {START_SEED}) over w, w2 and log n_b "
                                f"({STAGE1_NFEV} steps each), the best {N_REFINED} end points continued to convergence",
                      "bounds": {p: [BOUNDS[0][q], BOUNDS[1][q]] for q, p in enumerate(PARAMS)},
                      "bounds_why": BOUNDS_WHY,
                      "nfev": int(sol.nfev), "evaluations": n_eval, "status": int(sol.status),
                      "message": str(sol.message), "success": bool(sol.success), "cost": float(sol.cost),
                      "rms_log_misfit": float(np.sqrt(np.mean(sol.fun ** 2))),
                      "log_residuals": sol.fun.tolist(), "jacobian": sol.jac.tolist(),
                      "optimality": pg, "converged": _converged(sol, pg),
                      "gradient_cosine_tol": GRADIENT_COSINE_TOL,
                      "best_start": best, "starts": starts},
        "identifiability": identifiability(theta, per_seed, seeds),
        "bound_checks": bound_checks(theta, pg["active_bounds"], seeds, verbose),
        "method": "conventional damper (2.2.1) and the (2.4.24) damper with the feasible controller, thesis "
                  "vehicle, 1000 m of road at each speed, metrics after a 2 s settle, recorded at 1 ms; "
                  "python -m regen_suspension.calibration",
        "derived_on": date.today().isoformat(),
    }
    rec["optimizer"]["active_bounds_explained"] = explain_bounds(rec)
    if profile:
        rec["break_profile"] = break_profile(theta, seeds=seeds, verbose=verbose)
    return rec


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


#: the bumpy road's fit: the two-slope stand-in's PSD shape (w, w2, n_b held at its optimum) with bumps
#: (:class:`regen_suspension.roads.BumpyRoad`) at a fixed density; its level and the bumps' share are refitted.
#: (Freeing w and n_b as well moved them by 0.2 and 10 % and the misfit from 0.06 to 0.053 in 25 steps without
#: converging: the shape is not what the bumps change.)
BUMPY_PARAMS = ("log_gd_n0", "bump_share")
BUMPY_BOUNDS = ([BOUNDS[0][0], 0.02], [BOUNDS[1][0], 0.95])
BUMPY_WHY = {"log_gd_n0": BOUNDS_WHY["log_gd_n0"],
             "bump_share": "from 0.02 (a Gaussian road with a trace of bumps) to 0.95 (the bumps nearly all of the "
                           "PSD where they come closest to it; the Gaussian part keeps at least 5 % of it)"}
BUMPY_START_SHARES = (0.2, 0.6)  # two starts on either side of the share the free-shape run reached (0.31)
BUMPY_MAX_NFEV = 30
BUMPY_FILE = "city_road_bumpy.json"


def bumpy_road_of(x, seed: int, road_factor: float = 1.0, per_km: float = BUMPS["per_km"],
                  length_m: float = LENGTH_M) -> BumpyRoad:
    """The bumpy road of parameter vector ``x`` (:data:`BUMPY_PARAMS`) at ``per_km`` bumps per km."""
    ts = city_road_fit("two_slope")
    return BumpyRoad(gd_n0_m3=math.exp(x[0]), waviness=ts["waviness"], waviness_high=ts["waviness_high"],
                     break_cpm=ts["break_cpm"], bump_share=float(x[1]), bumps_per_km=float(per_km),
                     road_factor=road_factor, length_m=length_m, seed=int(seed), n_min_cpm=BAND_CPM[0],
                     n_max_cpm=BAND_CPM[1], label="calibration (bumpy)")


def bumpy_fit(per_km: float = BUMPS["per_km"], seeds=ENSEMBLE_SEEDS, verbose: bool = False,
              max_nfev: int = BUMPY_MAX_NFEV) -> dict:
    """Fit the bumpy road at ``per_km`` bumps per km to :data:`TARGETS`: a road of another distribution.

    The two-slope stand-in's PSD shape plus discrete bumps and potholes. The bumps raise the RMS
    generator power at the same PSD (a fourth-moment quantity), so the level is refitted with them,
    together with the bumps' share. Least squares (:data:`METHOD`) from each of
    :data:`BUMPY_START_SHARES` (the level started at the stand-in's) to convergence; the best end is
    stored. Returns the record of ``data/city_road_bumpy.json``: the road, the residuals, every start's
    end, status, message, evaluations, the Jacobian and the projected gradient.
    """
    ts = city_road_fit("two_slope")
    goal = np.log([t[5] for t in TARGETS])
    trace = []

    def resid(x):
        trace.append(1)
        try:
            r = np.log(ensemble_targets(lambda sd, f: bumpy_road_of(x, sd, f, per_km), seeds).mean(axis=0)) - goal
        except SimulationError:
            r = np.full(len(TARGETS), FAILED_RESIDUAL)
        if verbose:
            print("  " + " ".join(f"{p}={v:+.4f}" for p, v in zip(BUMPY_PARAMS, x)) + "  log-residuals "
                  + " ".join(f"{q:+.2e}" for q in r), flush=True)
        return r

    ends = []
    for share in BUMPY_START_SHARES:
        x0 = np.array([math.log(ts["gd_n0_m3"]), share])
        n0 = len(trace)
        sol = optimize.least_squares(resid, x0, bounds=BUMPY_BOUNDS, method=METHOD, x_scale=1.0, diff_step=1e-3,
                                     xtol=1e-6, ftol=1e-8, gtol=1e-8, max_nfev=max_nfev)
        pg = projected_gradient(sol.jac, sol.fun, sol.x, bounds=BUMPY_BOUNDS, names=BUMPY_PARAMS)
        ends.append((sol, pg, {"start": dict(zip(BUMPY_PARAMS, x0.tolist())), "end": dict(zip(BUMPY_PARAMS, sol.x.tolist())),
                               "rms_log_misfit": float(np.sqrt(np.mean(sol.fun ** 2))), "status": int(sol.status),
                               "message": str(sol.message), "nfev": int(sol.nfev), "evaluations": len(trace) - n0,
                               "max_gradient_cosine": pg["max_cosine"], "converged": _converged(sol, pg)}))
    sol, pg, _ = min(ends, key=lambda e: e[2]["rms_log_misfit"])
    vals = ensemble_targets(lambda sd, f: bumpy_road_of(sol.x, sd, f, per_km), seeds)
    m, lo, hi = interval95(vals)
    road = bumpy_road_of(sol.x, seeds[0], 1.0, per_km)
    return {
        "description": "Bumpy city road: the two-slope stand-in's PSD shape with raised-cosine bumps and potholes "
                       "(regen_suspension.roads.BumpyRoad), its level and the bumps' share fitted to the same four "
                       "numbers; NOT measured data",
        "gd_n0_m3": road.gd_n0_m3, "waviness": road.waviness, "waviness_high": road.waviness_high,
        "break_cpm": road.break_cpm, "bump_share": road.bump_share, "bumps_per_km": road.bumps_per_km,
        "bump_length_m": list(road.bump_length_m), "bump_height_m": road.bump_height_m,
        "iso8608_class": iso8608_class_of(road.gd_n0_m3), "length_m": LENGTH_M, "n_min_cpm": BAND_CPM[0],
        "n_max_cpm": BAND_CPM[1], "seed": int(seeds[0]), "ensemble_seeds": [int(s) for s in seeds],
        "targets": [{"id": t[0], "thesis_value": t[5], "ensemble_mean": float(m[q]), "ci95_low": float(lo[q]),
                     "ci95_high": float(hi[q]), "log_residual": float(sol.fun[q]), "per_seed": vals[:, q].tolist()}
                    for q, t in enumerate(TARGETS)],
        "rms_log_misfit": float(np.sqrt(np.mean(sol.fun ** 2))),
        "optimizer": {"method": f"scipy least_squares ({METHOD}) from each start share, the level from the "
                                "two-slope stand-in's", "params": list(BUMPY_PARAMS),
                      "bounds": {p: [BUMPY_BOUNDS[0][q], BUMPY_BOUNDS[1][q]] for q, p in enumerate(BUMPY_PARAMS)},
                      "bounds_why": BUMPY_WHY, "x": sol.x.tolist(), "status": int(sol.status),
                      "message": str(sol.message), "success": bool(sol.success), "nfev": int(sol.nfev),
                      "evaluations": len(trace), "log_residuals": sol.fun.tolist(), "jacobian": sol.jac.tolist(),
                      "optimality": pg, "starts": [e[2] for e in ends],
                      "converged": all(e[2]["converged"] for e in ends)},
        "method": "as the two-slope stand-in's (python -m regen_suspension.calibration --bumpy)",
        "derived_on": date.today().isoformat(),
    }


def single_slope_on_ensemble(seeds=ENSEMBLE_SEEDS) -> list:
    """The four targets on the single-slope stand-in, as ensemble means (for the before/after report)."""
    with open(data_dir() / STAND_INS["single_slope"][0]) as fh:
        old = json.load(fh)
    vals = ensemble_targets(lambda sd, factor: RandomRoad(gd_n0_m3=old["gd_n0_m3"], waviness=old["waviness"],
                                                          length_m=LENGTH_M, seed=sd, road_factor=factor), seeds)
    m, lo, hi = interval95(vals)
    return [{"id": t[0], "thesis_value": t[5], "ensemble_mean": float(m[q]), "ci95_low": float(lo[q]),
             "ci95_high": float(hi[q])} for q, t in enumerate(TARGETS)]


def main(argv=None) -> int:
    """Re-derive ``data/city_road_standin.json``; a search that does not converge leaves it untouched (exit 1).

    ``--bumpy``: re-derive ``data/city_road_bumpy.json`` (:func:`bumpy_fit`) instead, on the same rule.
    """
    args = sys.argv[1:] if argv is None else argv
    if "--bumpy" in args:
        rec = bumpy_fit(verbose=True)
        ok = rec["optimizer"]["converged"]
        path = data_dir() / BUMPY_FILE if ok else runs_dir() / "city_road_bumpy.unconverged.json"
        write_atomic(path, json.dumps(rec, indent=2) + "\n")
        print(f"{'wrote' if ok else 'not converged; wrote'} {path}: RMS log misfit {rec['rms_log_misfit']:.4f}, "
              f"bump share {rec['bump_share']:.3f}, height {1e3 * rec['bump_height_m']:.1f} mm",
              file=sys.stdout if ok else sys.stderr)
        return 0 if ok else 1
    rec = fit(verbose=True, profile="--no-profile" not in args)
    if not rec["optimizer"]["converged"]:
        kept = runs_dir() / "city_road_standin.unconverged.json"
        write_atomic(kept, json.dumps(rec, indent=2) + "\n")
        print(f"not converged ({rec['optimizer']['message']}; largest gradient cosine "
              f"{rec['optimizer']['optimality']['max_cosine']:.2g}): data/city_road_standin.json left as it was, "
              f"the search written to {kept}", file=sys.stderr)
        return 1
    rec["single_slope_on_ensemble"] = single_slope_on_ensemble()
    path = data_dir() / STAND_INS["two_slope"][0]
    if "--no-bands" not in args:
        rec["band_feasibility"] = band_feasibility(verbose=True)
    else:  # it starts from the single-slope road, not from this fit: the stored one still holds
        rec["band_feasibility"] = json.loads(path.read_text())["band_feasibility"]
    path.write_text(json.dumps(rec, indent=2) + "\n")
    print(f"wrote {path}: Gd(n0) = {rec['gd_n0_m3']:.4e} m^3 (ISO 8608 class {rec['iso8608_class']}), "
          f"w = {rec['waviness']:.4f}, w2 = {rec['waviness_high']:.4f}, n_b = {rec['break_cpm']:.4f} cycles/m; "
          f"condition number {rec['identifiability']['condition_number']:.3g}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
