"""The step rule of the road cases, measured: how far each metric moves when the step is halved.

The automatic step (:func:`regen_suspension.simulation.choose_dt`) is the smallest of a cap
(:data:`~regen_suspension.simulation.DT_MAX_S`), a stability bound and
:data:`~regen_suspension.simulation.STEPS_PER_PERIOD` steps per period of the highest input
frequency. A rule is accurate enough when halving the step it gives moves no road metric by more
than :data:`TOLERANCE` (0.1 %) of itself, and no tracking error by more than 0.1 % of the target.
:func:`study` measures that for each rule of :data:`RULES` over every damper and switching policy,
both circuits, the coil's inductance, the quarter, half and full car, both stand-in roads and
10-80 km/h, on the roads' full length, the metrics sampled as the speed sweeps sample them (every
1 ms, or every step where the step is longer). ``data/step_rule_convergence.csv`` keeps the result
(one row per rule and case), written with ``data/step_rule_sampling.csv`` (:func:`sampling`) by

    python -m regen_suspension.step_rule            # about 5 minutes on two cores

What the files show (``tests/test_step_rule.py`` holds each statement to them):

* The rule in use (1 ms, 10 steps per period) meets the bar on all 112 cases.
* A cap of 2 ms (10 steps per period) would take 0.67 of the steps and misses on two cases, by
  ``tracking_rel`` of the voltage-switched symmetric law at 30 km/h; a cap of 2 ms with 6 steps per
  period would take 0.52 and misses on six, also by the lift-off fraction at 50 km/h off-road.
* Those misses are the metrics' sampling, not the integration. With the integration converged (a
  fixed 0.15 ms step) and only the interval between the samples the metrics are computed from
  changed (0.15-1.2 ms, :func:`sampling`), the voltage-switched symmetric law's tracking error moves
  by 1.7 % and its charging fraction by 5e-4, the lift-off fraction at 50 km/h off-road by 6e-3, and
  the mean POB by 1.5e-4 to 5e-4 (every policy), while the RMS acceleration and the DLC move by
  less than 2e-4. That the estimators are the limit is established; which part of each estimator is
  not. For the tracking error it fits the cause recorded for the 9 Hz sine in ``tests/test_model.py``
  (KNOWN_UNRESOLVED: the force error lives in the infeasible band just above the charging threshold,
  which Zdot crosses within a sample, and is not integrated over the band), not tested separately
  here. Under the rule in use a halved step is sampled at the same 1 ms wherever the step is at most
  1 ms, so the bar there measures the integration; a looser rule's longer step also coarsens the
  sampling.

So the rule stays until those metrics stop depending on where the samples fall (accumulated at every
step inside the kernel, or integrated over the band). It also means that the voltage-switched
policy's tracking error carries a sampling error of that order in every table that reports it.

A rule is tried by passing its cap and setting the steps per period for the duration of the run
(:func:`with_steps_per_period`): the study is a measurement tool, not a way to run the model at another rule.
"""
from __future__ import annotations

import argparse
import contextlib
import math
import sys

import pandas as pd

from . import dampers as D
from . import simulation as S
from . import vehicles as VH
from .parameters import converter_circuit, thesis_generator
from .paths import data_dir
from .roads import city_road, offroad_road

TOLERANCE = 1e-3  #: the rule's bar: halving the step moves no metric by more than this, relative
SPEEDS_KMH = (10.0, 20.0, 30.0, 50.0, 80.0)
#: (cap in s, steps per period) of each rule studied: the one in use first, then two looser ones
RULES = ((1e-3, 10), (2e-3, 10), (2e-3, 6))
FILE = "step_rule_convergence.csv"
RECORD_DT_S = 1e-3  #: samples at most this far apart, or one per step where the step is longer (as the speed sweeps)


def cases(length_m: float | None = None) -> list[tuple[str, dict]]:
    """``(label, simulate keyword arguments)`` of the study: every damper kind and policy, both circuits,
    the inductance, the three models, both roads, :data:`SPEEDS_KMH`."""
    out = []
    roads = (city_road(length_m=length_m), offroad_road(length_m=length_m))
    quarter = [("conventional", D.conventional(), {}), ("fixed Re 40 ohm", D.fixed_re(40.0), {})]
    for law in ("discontinuous_asymmetric", "continuous_asymmetric", "continuous_symmetric"):
        quarter.append((f"{law} feasible", D.regenerative(law), {}))
    for law in ("discontinuous_asymmetric", "continuous_symmetric"):
        quarter.append((f"{law} voltage_switched", D.regenerative(law, "voltage_switched"), {}))
    quarter += [("continuous_symmetric as_printed", D.regenerative("continuous_symmetric", "as_printed"), {}),
                ("continuous_asymmetric converter", D.regenerative(), {"circuit": converter_circuit()}),
                ("continuous_asymmetric inductance", D.regenerative(), {"generator": thesis_generator(inductance=True)})]
    for road in roads:
        for s in SPEEDS_KMH:
            for label, d, kw in quarter:
                out.append((f"quarter, {road.name}, {s:g} km/h, {label}", dict(road=road, damper=d, speed_kmh=s, **kw)))
    for kind in ("half", "full"):
        car = VH.vehicle_preset("thesis_car", kind)
        gen, circ, _units = VH.sized_circuit(car, sizing="units")
        for s in (10.0, 30.0, 80.0):
            for name, pol in (("continuous_symmetric", "feasible"), ("discontinuous_asymmetric", "voltage_switched")):
                out.append((f"{kind}, {roads[0].name}, {s:g} km/h, {name} {pol}",
                            dict(road=roads[0], damper=VH.vehicle_damper(car, name, pol), speed_kmh=s, vehicle=car,
                                 generator=gen, circuit=circ)))
    return out


@contextlib.contextmanager
def with_steps_per_period(n: int):
    """``n`` steps per period of the highest input frequency inside the block, for every model; restored after.

    The step rule reads :data:`~regen_suspension.simulation.STEPS_PER_PERIOD` when it runs, so a given step
    is also checked against ``n``; the cap is an argument (``dt_max_s``) and needs no such setting.
    """
    old = S.STEPS_PER_PERIOD
    S.STEPS_PER_PERIOD = int(n)
    try:
        yield
    finally:
        S.STEPS_PER_PERIOD = old


def compare(kw: dict, dt_max_s: float = None, steps_per_period: int = None) -> dict:
    """Metrics at a rule's step and at half of it: the step, the metric that moved most, the tracking error's change.

    The rule defaults to the one in use (:data:`~regen_suspension.simulation.DT_MAX_S`,
    :data:`~regen_suspension.simulation.STEPS_PER_PERIOD`).
    """
    cap = S.DT_MAX_S if dt_max_s is None else dt_max_s
    spp = S.STEPS_PER_PERIOD if steps_per_period is None else steps_per_period
    kw = dict(kw, record_dt_s=RECORD_DT_S)
    with with_steps_per_period(spp):
        base = S.prepare_case(dt_max_s=cap, **kw)
        a = S.simulate(dt_s=base.dt_s, **kw).metrics().astype(float)
        b = S.simulate(dt_s=base.dt_s / 2, **kw).metrics().astype(float)
    track = [k for k in a.index if k.startswith("tracking_rel")]
    track_change = float((a[track] - b[track]).abs().max()) if track else 0.0  # already relative to the target
    # a metric that is 0 at both steps (no lift-off) agrees exactly; one that is 0 at one step only moved by inf
    keep = [k for k in a.index if k not in track and ((a[k] != 0) or (b[k] != 0))]
    rel = ((a[keep] - b[keep]).abs() / b[keep].abs()).dropna()
    worst = rel.idxmax() if len(rel) else ""
    top = float(rel.max()) if len(rel) else math.nan
    return {"dt_s": base.dt_s, "steps": base.n_steps, "metrics": int(len(rel)), "worst_metric": worst,
            "max_rel_change": top, "tracking_change": track_change,
            "meets_bar": bool(top <= TOLERANCE and track_change <= TOLERANCE)}


def study(rules=RULES, length_m: float | None = None) -> pd.DataFrame:
    """:func:`compare` for every rule of ``rules`` and every case of :func:`cases`; one row per (rule, case)."""
    rows = []
    for cap, spp in rules:
        for label, kw in cases(length_m):
            rows.append({"dt_max_s": cap, "steps_per_period": spp, "case": label, **compare(kw, cap, spp)})
    return pd.DataFrame(rows)


def summary(df: pd.DataFrame) -> pd.DataFrame:
    """Per rule: cases, how many meet the bar, the largest changes and where, and the steps over the rule in use's."""
    out = []
    for (cap, spp), g in df.groupby(["dt_max_s", "steps_per_period"], sort=False):
        worst = g.loc[g["max_rel_change"].idxmax()]
        track = g.loc[g["tracking_change"].idxmax()]
        out.append({"dt_max_s": cap, "steps_per_period": spp, "cases": len(g), "meet_bar": int(g["meets_bar"].sum()),
                    "max_rel_change": worst["max_rel_change"], "at": f"{worst['worst_metric']}, {worst['case']}",
                    "max_tracking_change": track["tracking_change"], "tracking_at": track["case"],
                    "road_steps": int(g.loc[~g["case"].str.contains("inductance"), "steps"].sum())})
    res = pd.DataFrame(out)
    res["steps_vs_first"] = res["road_steps"] / res["road_steps"].iloc[0]
    return res


#: the cases of :func:`sampling`: the voltage-switched laws' tracking error and charging fraction, the feasible
#: policy beside them, and the lift-off fraction where the looser rule missed on it
SAMPLING_CASES = ("quarter, city (two-slope stand-in), 30 km/h, continuous_symmetric voltage_switched",
                  "quarter, city (two-slope stand-in), 30 km/h, discontinuous_asymmetric voltage_switched",
                  "quarter, city (two-slope stand-in), 30 km/h, continuous_symmetric feasible",
                  "quarter, off-road (two-slope stand-in x1.5), 50 km/h, continuous_symmetric feasible")
SAMPLING_DT_S = 1.5e-4  #: the fixed step of :func:`sampling`: the integration's own change from here is < 1e-6
SAMPLING_INTERVALS_S = (1.2e-3, 1e-3, 9e-4, 6e-4, 3e-4, 1.5e-4)
SAMPLED_METRICS = ("tracking_rel", "charging_fraction", "liftoff_fraction", "rms_acc_mps2", "dlc", "mean_pob_w")
SAMPLING_FILE = "step_rule_sampling.csv"


def sampling(labels=SAMPLING_CASES, dt_s: float = SAMPLING_DT_S, intervals=SAMPLING_INTERVALS_S) -> pd.DataFrame:
    """The metrics of each case at one fixed step, computed from samples ``intervals`` apart (s).

    The integration is the same run in every row of a case; what changes is only where the samples fall.
    One row per (case, interval) with :data:`SAMPLED_METRICS`.
    """
    by_label = dict(cases())
    rows = []
    for label in labels:
        for rec in intervals:
            m = S.simulate(dt_s=dt_s, **dict(by_label[label], record_dt_s=rec)).metrics()
            rows.append({"case": label, "dt_s": dt_s, "record_dt_s": rec} | {k: float(m[k]) for k in SAMPLED_METRICS})
    return pd.DataFrame(rows)


def sampling_spread(df: pd.DataFrame) -> pd.DataFrame:
    """Per case and metric of :func:`sampling`: (max - min) / |mean| over the sample intervals.

    NaN where the metric is round-off (|mean| < 1e-12: no lift-off, or the feasible policy's tracking error).
    """
    g = df.groupby("case", sort=False)[list(SAMPLED_METRICS)]
    mean = g.mean().abs()
    return (g.max() - g.min()) / mean.where(mean >= 1e-12)


def stored() -> pd.DataFrame:
    """The study as ``data/step_rule_convergence.csv`` keeps it."""
    return pd.read_csv(data_dir() / FILE)


def stored_sampling() -> pd.DataFrame:
    """:func:`sampling` as ``data/step_rule_sampling.csv`` keeps it."""
    return pd.read_csv(data_dir() / SAMPLING_FILE)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", default=str(data_dir()), help="the folder the two CSV files are written to")
    args = ap.parse_args(argv)
    df = study()
    df.to_csv(f"{args.out}/{FILE}", index=False)
    sp = sampling()
    sp.to_csv(f"{args.out}/{SAMPLING_FILE}", index=False)
    with pd.option_context("display.width", 200, "display.max_colwidth", 90):
        print(summary(df).to_string(index=False))
        print(sampling_spread(sp).to_string(float_format=lambda x: f"{x:.2e}"))
    print(f"written to {args.out}/{FILE} and {args.out}/{SAMPLING_FILE}")
    used = df[(df["dt_max_s"] == S.DT_MAX_S) & (df["steps_per_period"] == S.STEPS_PER_PERIOD)]
    return 0 if used["meets_bar"].all() else 1


if __name__ == "__main__":
    sys.exit(main())
