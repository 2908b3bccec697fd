"""Benchmark of the simulation core (``make bench``).

Writes ``runs/bench.json`` and prints a table. Times are wall-clock medians
of 3 repetitions after a warm-up, measured in this one process, so ratios
between them are meaningful on a noisy machine.

Keys
----
sine_sweep_s
    150 frequencies 0.1-15 Hz, 0.01 m, continuous asymmetric damper,
    feasible policy, >= 20 s of model time each, steady-state metrics.
baseline_s_per_case
    The same model through :func:`regen_suspension.model.make_rhs` (plain
    Python) in ``solve_ivp`` RK45, rtol 1e-6, atol 1e-9, max_step 1e-3, 20 s,
    on 3 of the frequencies.
speedup_vs_solve_ivp
    baseline_s_per_case / (sine_sweep_s / 150).
max_rel_err
    Peak acceleration, peak force and mean generator power of the sweep set
    against solve_ivp DOP853 at rtol 1e-10 (atol 1e-12) on 1, 9 and 15 Hz,
    both sampled on the sweep's grid and reduced by the same metric code.
road_case_s
    One 60 s city-road run at 50 km/h with all channels (DataFrame built).
full_car_road_case_s
    The same on the thesis car as a full car (:func:`regen_suspension.vehicles.thesis_car`): four
    regenerative dampers, isotropic left/right tracks, the rear delayed; all channels (DataFrame
    built). The same compiled integrator as the quarter car's.
switched_sweep_s, switched_over_feasible
    The sine sweep of ``sine_sweep_s`` with the (2.2.1) target and the voltage-switched policy,
    whose force jumps at the threshold: every switch is located within its step (Illinois on the
    held mode). ``switched_over_feasible``, the cost of the location, is the median of five ratios, each
    of the two sweeps run one after the other (``switched_over_feasible_pairs``: the seconds of each pair);
    ``switched_sweep_s`` is the median of those switched sweeps.
switched_peak_trans_default, switched_peak_trans_fine
    Its body-mode peak of the acceleration transmissibility at 1 Hz with the default step and with
    0.1 ms (the README quotes it; 2.46 and 2.51 before the switches were located).
speed_sweep_s
    8 speeds x 2 roads x 4 dampers over the stand-in's full length, metrics only.
widget_update_s
    One slider change of the chapter-4 energy panel (60 s random-road run,
    metrics, redraw into PNG with the Agg backend), on the real callback:
    median of 3 changes of the Re slider.
vehicle_panel_update_s
    One speed-slider move of chapter 7's full-car panel (30 s of a full car with four regenerative
    dampers, its metrics and the redraw): median of 3 moves. Measured, no target.
panel_update_max_s
    The slowest single slider move over every enabled slider of the three
    panels (each moved to the end of its range farther from its value, for
    the default damper and for the fixed-Re damper), real callback including
    the redraw; ``panel_update_detail`` has every move. The browser test adds
    the comm round trip and the image decode on top.
bad_parameter_exit_s
    ``python -m regen_suspension.workflow.batch -p speed_kmh -5`` in a fresh process:
    start-up, import, validation, one-line error.
guard_refusal_s, guard_refusal_peak_mb
    ``simulate(SineRoad(0.01, 1e6))``, refused by the input-frequency limit:
    time of the call and the peak Python-traced allocation.
library_sweep_points_per_s
    :func:`regen_suspension.sweeps.grid_sweep` in-process: 64 points of the city road, 1000 m each,
    40 and 60 km/h x fixed Re 0-600 ohm (32 values), metrics only; points / median time.
    ``library_sweep_integrate_s`` is the integration alone of the same 64 cases, recorded (the rest is the
    metrics and the case set-up). The sweep reduces each point while it integrates
    (:mod:`regen_suspension.streamed`); ``library_sweep_recorded_points_per_s`` is the same 64 cases run
    recorded and reduced afterwards (the path before), and ``streamed_over_recorded`` the time ratio.
dask_vs_serial_ratio
    The same sweep on a ``dask.distributed.LocalCluster`` of 2 worker processes x 1 thread
    (:func:`regen_suspension.workflow.dask_workers.dask_executor`, chunks of 16, workers warm) over the in-process time:
    the median of five ratios, each of a Dask sweep and an in-process sweep run one after the other
    (``dask_vs_serial_pairs``: the seconds of each pair, Dask first; see :func:`_paired_times`). Taken from two
    medians minutes apart, as before 2026-12-24, the ratio scattered 1.24-1.69 over runs of unchanged code; three
    alternating pairs in one process gave 1.04, 0.78 and 1.24 while the in-process time itself moved 0.77-1.00 s.
papermill_overhead_s_per_case
    ``python -m regen_suspension.workflow.papermill_sweep`` on 8 cases of ``04_energy_regeneration`` (headline cells,
    8 speeds) with the runner's default workers (one per core): the mean per case of its wall time minus the
    notebook's own compute (the sum of its cells' run times): the kernel's start and exit, parameter
    injection, writing, and a worker's process start-up (papermill's import) in its first case. ``papermill_overhead_s_per_case_4_workers``: the same with 4 workers on the 2 cores,
    where a case's wall time also holds its waits for a core.
road_metrics_pass_speedup
    The road metrics of the library sweep's 64 runs, one thread, a batch of records at a time: the estimators on the channel arrays
    (:func:`~regen_suspension.metrics.road_metrics_from_columns`, ``road_metrics_columns_s``) over the
    compiled pass over the records that :func:`~regen_suspension.metrics.road_metrics` runs
    (``road_metrics_pass_s``). Measured, no target.
ns_per_rk4_step_per_core, ns_per_rk4_step_detail
    The compiled loop's cost per RK4 step: the library sweep's integration time (its median) times
    the threads it ran on, over the main-loop steps of its 64 cases (a located switch's extra RK4
    pieces count as part of the step they refine). Beside the 0.1 us budget of a few dozen flops and a
    tanh per stage. ``ns_per_rk4_step_detail`` gives the same for the library grid with the
    conventional damper (no controller, no switches) and the continuous asymmetric law with the
    feasible controller (no located switches), so what a controller and the located switches add
    shows.
unrolled_speedup, unrolled_speedup_detail
    Why :mod:`regen_suspension.unrolled` writes code: the generic array kernel's time over the
    unrolled loop's, on the same prepared cases in this process (bit-identical results), for three
    user-facing figures: a slider's road case (60 s of the city road at 50 km/h, quarter car), a
    full-car road case (the same, four wheels) and the library sweep's 64 cases; integration only.
    Each is the median of five ratios, each of the two loops run one after the other
    (``unrolled_speedup_pairs``: the seconds of each pair, unrolled first). The smallest of the three is
    ``unrolled_speedup``; the code generation stays while it is above 1.5.
    Since the physics counts no array references (:data:`regen_suspension._twins.NO_REFCOUNT`) the
    full car's figure is below that (1.24-1.38 on 2026-12-24; the quarter car's 2.3-3.7).
warmup_s
    Import plus first calls with an empty compilation cache, in a fresh
    process.
peak_rss_mb
    Peak resident memory of this process.
"""
from __future__ import annotations

import argparse
import json
import os
import resource
import statistics
import subprocess
import sys
import tempfile
import time
import tracemalloc
from pathlib import Path

import numpy as np
import pandas as pd
from scipy.integrate import solve_ivp

import regen_suspension as rs
from .. import dampers as D
from .. import metrics, sweeps, vehicles
from ..dampers import regenerative
from ..integrator import _record
from ..metrics import sine_metrics
from ..model import make_rhs, pack_params
from ..roads import SineRoad, city_road
from ..simulation import N_CH, Run, prepare_case, run_batches, run_cases
from ..sweeps import sine_duration_s
from ..widgets import EnergyPanel, ForceVelocityPanel, RidePanel, VehiclePanel

TARGETS = {
    "sine_sweep_s": ("<=", 2.0),
    "speedup_vs_solve_ivp": (">=", 300.0),
    "max_rel_err": ("<=", 0.002),
    "road_case_s": ("<=", 0.05),
    "full_car_road_case_s": ("<=", 0.2),
    "speed_sweep_s": ("<=", 5.0),
    "warmup_s": ("<=", 15.0),
    "unrolled_speedup": (">=", 1.5),
    "library_sweep_points_per_s": (">=", 100.0),
    "ns_per_rk4_step_per_core": ("<=", 100.0),
    "dask_vs_serial_ratio": ("<=", 1.2),  # issue 20's targets
    "switched_over_feasible": ("<=", 1.6),
    "papermill_overhead_s_per_case": ("<=", 2.0),
    "widget_update_s": ("<=", 0.3),
    "panel_update_max_s": ("<=", 0.3),
    "bad_parameter_exit_s": ("<=", 2.0),
    "guard_refusal_s": ("<=", 1.0),
    "guard_refusal_peak_mb": ("<=", 1000.0),
    "peak_rss_mb": ("<=", 1000.0),
}

SINE_FREQS = np.linspace(0.1, 15.0, 150)
CHECK_FREQS = (1.0, 9.0, 15.0)


def _median_time(fn, reps=3):
    times = []
    for _ in range(reps):
        t = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t)
    return statistics.median(times)


def _paired_times(first, second, pairs=5) -> list[list[float]]:
    """``[[seconds of first, seconds of second], ...]``: the two timed one after the other, ``pairs`` times.

    A ratio of two figures is taken within each pair: the machine's speed drifts by tens of % within a
    minute, more than such a ratio is asked to tell. The full car's ``unrolled_speedup``, three runs of one
    loop and then three of the other, once came out at 0.80; five pairs of the same code, straight after,
    gave ratios of 1.00-1.33, median 1.27.
    """
    out = []
    for _ in range(pairs):
        t = time.perf_counter()
        first()
        a = time.perf_counter() - t
        t = time.perf_counter()
        second()
        out.append([a, time.perf_counter() - t])
    return out


def _reference_metrics(freq_hz, method, **tol):
    """Sine metrics of the same case integrated by solve_ivp, sampled on the kernel's grid."""


    dur = sine_duration_s(freq_hz)
    road = SineRoad(0.01, freq_hz)
    case = prepare_case(road, D.regenerative(), None, dur)
    xo, vo = road.functions()
    f = make_rhs(case.p, xo, vo)
    t_eval = np.arange(case.n_steps + 1) * case.dt_s
    sol = solve_ivp(f, (0.0, t_eval[-1]), case.y0, method=method, t_eval=t_eval, **tol)
    if not sol.success:
        raise RuntimeError(f"solve_ivp {method} failed at {freq_hz} Hz: {sol.message}")
    rec = _records_from_states(case, sol.y.T)
    return sine_metrics(Run(case, rec))


def _records_from_states(case, states):
    """Recorded channels for given states, through the same compiled output function."""

    xo, vo = case.inputs()
    out = np.empty((states.shape[0], N_CH))
    mdl = (case.wheel_params, np.ascontiguousarray(case.geometry[:, :3]), case.inv_mass, case.n_body,
           np.zeros(1, np.int64))
    for r in range(states.shape[0]):
        _record(out[r], np.ascontiguousarray(states[r]), xo[2 * r: 2 * r + 1], vo[2 * r: 2 * r + 1], mdl)
    return out


def _baseline_s_per_case(freqs=(1.0, 9.0, 15.0)):
    """solve_ivp RK45 on the plain-Python right-hand side, 20 s each."""


    times = []
    p = pack_params(damper=D.regenerative())
    for fq in freqs:
        xo, vo = SineRoad(0.01, fq).functions()
        f = make_rhs(p, xo, vo)
        t0 = time.perf_counter()
        sol = solve_ivp(f, (0.0, 20.0), np.zeros(5), method="RK45", rtol=1e-6, atol=1e-9, max_step=1e-3)
        times.append(time.perf_counter() - t0)
        if not sol.success:
            raise RuntimeError(sol.message)
    return statistics.mean(times)


def _warmup_cold() -> float:
    """First-call cost in a fresh process with an empty compiled cache."""
    code = (
        "import time; t=time.perf_counter();"
        "import regen_suspension as rs;"
        "rs.simulate(rs.SineRoad(0.01, 1.0));"
        "rs.sine_sweep([1.0, 2.0]);"
        "rs.speed_sweep([30.0], rs.city_road(length_m=200), ['conventional', 'continuous_symmetric']);"
        "print(time.perf_counter()-t)"
    )
    with tempfile.TemporaryDirectory() as d:
        env = dict(os.environ, REGEN_COMPILED_DIR=d)
        res = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True, check=True)
    return float(res.stdout.strip().splitlines()[-1])


def _panel_moves() -> list[dict]:
    """Every enabled slider of every panel moved once to its far end: the callback's time."""

    moves = []
    for cls in (ForceVelocityPanel, RidePanel, EnergyPanel):
        for damper in ("continuous_asymmetric", "fixed_re"):
            panel = cls(damper=damper)
            for key, c in panel.controls.items():
                if not hasattr(c, "continuous_update") or c.disabled:
                    continue
                old = c.value
                c.value = c.min if abs(old - c.min) > abs(old - c.max) else c.max
                moves.append({"panel": cls.__name__, "damper": damper, "slider": key, "value": c.value,
                              "update_s": panel.last_update_s})
                c.value = old
    return moves


LIBRARY_GRID = {"speed_kmh": [40.0, 60.0], "damper": "fixed_re", "re_ohm": list(np.linspace(0.0, 600.0, 32)),
                "length_m": 1000.0}


def _ns_per_step(cases, seconds: float) -> float:
    """Nanoseconds per main-loop RK4 step per thread of ``cases`` integrated in ``seconds``."""
    import numba

    return seconds * numba.get_num_threads() / sum(c.n_steps for c in cases) * 1e9


def _sweep_keys() -> dict:
    """library_sweep_points_per_s, library_sweep_integrate_s, dask_vs_serial_ratio, papermill_overhead_s_per_case."""

    out = {}
    n = len(sweeps.grid_points(LIBRARY_GRID))
    sweeps.grid_sweep(LIBRARY_GRID, progress=False)
    serial = _median_time(lambda: sweeps.grid_sweep(LIBRARY_GRID, progress=False))
    out["library_sweep_points_per_s"] = n / serial
    cases = [sweeps.point_case(p) for p in sweeps.grid_points(LIBRARY_GRID)]
    recorded = _median_time(lambda: sweeps.run_many(cases, lambda run: run.metrics(), "record"))
    out["library_sweep_recorded_points_per_s"] = n / recorded
    out["streamed_over_recorded"] = serial / recorded
    cases = [sweeps.point_case(p) for p in sweeps.grid_points(LIBRARY_GRID)]
    out["library_sweep_integrate_s"] = _median_time(lambda: [None for _ in run_batches(cases)])
    out["library_sweep_s"] = serial
    out["ns_per_rk4_step_per_core"] = _ns_per_step(cases, out["library_sweep_integrate_s"])
    detail = {}
    for damper in ("conventional", "continuous_asymmetric"):
        grid = {k: v for k, v in LIBRARY_GRID.items() if k != "re_ohm"} | {"damper": damper}
        same = [sweeps.point_case(p) for p in sweeps.grid_points(grid)] * (len(cases) // 2)  # 64 cases, as the library's
        list(run_batches(same[:1]))
        detail[damper] = _ns_per_step(same, _median_time(lambda: [None for _ in run_batches(same)]))
    detail["fixed_re (the library sweep)"] = out["ns_per_rk4_step_per_core"]
    out["ns_per_rk4_step_detail"] = detail
    out["road_metrics_pass_s"] = out["road_metrics_columns_s"] = 0.0
    for batch in run_batches(cases):  # a batch's records at a time (all 64 runs would hold 0.6 GB)
        runs = [cases[idx].result(rec, copy=False) for idx, rec, _ in batch]
        rs.road_metrics(runs[0])
        out["road_metrics_pass_s"] += _median_time(lambda: [rs.road_metrics(r) for r in runs])
        out["road_metrics_columns_s"] += _median_time(lambda: [metrics.road_metrics_from_columns(r) for r in runs])
    out["road_metrics_pass_speedup"] = out["road_metrics_columns_s"] / out["road_metrics_pass_s"]

    from distributed import Client, LocalCluster  # optional: only the Dask keys need it

    from .dask_workers import dask_executor

    with LocalCluster(n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None) as cl, \
            Client(cl) as client:
        ex = dask_executor(client)  # the workers load the compiled cache the serial sweep filled
        sweeps.grid_sweep(LIBRARY_GRID, executor=ex, chunk_size=16, progress=False)  # warm the workers
        pairs = _paired_times(lambda: sweeps.grid_sweep(LIBRARY_GRID, executor=ex, chunk_size=16, progress=False),
                              lambda: sweeps.grid_sweep(LIBRARY_GRID, progress=False))
    out["dask_sweep_s"] = statistics.median(d for d, _ in pairs)
    out["dask_vs_serial_pairs"] = pairs
    out["dask_vs_serial_ratio"] = statistics.median(d / s for d, s in pairs)


    # oversubscribed (4 at once on this machine's 2 cores: a case's wall time also holds its waits for a core;
    # this first sweep also fills the results cache the notebook reads), then at the runner's default, one per core
    for workers, suffix in ((4, "_4_workers"), (os.cpu_count() or 1, "")):
        with tempfile.TemporaryDirectory() as d:
            spec = Path(d) / "bench.yaml"
            spec.write_text("notebook: 04_energy_regeneration\n"
                            f"output: {d}/out\n"
                            "cells: headline\n"
                            "parameters:\n"
                            "  speed_kmh: [10.0, 20.0, 30.0, 40.0, 50.0, 60.0, 70.0, 80.0]\n")
            t = time.perf_counter()
            res = subprocess.run([sys.executable, "-m", "regen_suspension.workflow.papermill_sweep", str(spec),
                                  "--workers", str(workers), "--no-progress"], capture_output=True, text=True)
            wall = time.perf_counter() - t
            if res.returncode != 0:
                raise RuntimeError(f"benchmark sweep failed: {res.stderr[-2000:]}")
            table = pd.read_csv(Path(d) / "out" / "results.csv")
        out[f"papermill_sweep_wall_s{suffix}"] = wall
        out[f"papermill_compute_s_per_case{suffix}"] = float(table["compute_s"].mean())
        out[f"papermill_overhead_s_per_case{suffix}"] = float((table["duration_s"] - table["compute_s"]).mean())
    return out


def _unrolled_keys() -> dict:
    """unrolled_speedup and its detail: generic over unrolled integration time on three figures."""

    city = city_road()
    figures = {
        "slider_road_case": [prepare_case(city, regenerative(), 50.0, 60.0)],
        "full_car_road_case": [prepare_case(city, regenerative(), 50.0, 60.0, vehicle=vehicles.thesis_car("full"))],
        "library_sweep": [sweeps.point_case(p) for p in sweeps.grid_points(LIBRARY_GRID)],
    }
    detail, pairs = {}, {}
    for name, cases in figures.items():
        run = {g: (lambda g=g: [None for _ in run_cases(cases, generic=g)]) for g in (False, True)}
        run[False]()  # compiled or loaded
        run[True]()
        pairs[name] = _paired_times(run[False], run[True])
        detail[name] = statistics.median(b / a for a, b in pairs[name])
    return {"unrolled_speedup": min(detail.values()), "unrolled_speedup_detail": detail, "unrolled_speedup_pairs": pairs}


def run_benchmark() -> dict:

    out: dict = {}
    out["warmup_s"] = _warmup_cold()

    # warm-up in this process
    rs.sine_sweep(SINE_FREQS[:4])
    city = rs.city_road()
    rs.simulate(city, D.regenerative(), 50.0, 1.0)

    sweep_holder = {}

    def sine():
        sweep_holder["df"] = rs.sine_sweep(SINE_FREQS, 0.01, D.regenerative())

    out["sine_sweep_s"] = _median_time(sine)
    df = sweep_holder["df"]
    if (df["error"] != "").any():
        raise RuntimeError(f"sine sweep had failures: {df.loc[df['error'] != '', 'error'].tolist()}")

    out["baseline_s_per_case"] = _baseline_s_per_case()
    out["speedup_vs_solve_ivp"] = out["baseline_s_per_case"] / (out["sine_sweep_s"] / len(SINE_FREQS))

    # accuracy against DOP853 at rtol 1e-10, on the same grid and through the same metric code
    errs = {}
    fast = rs.sine_sweep(np.array(CHECK_FREQS), 0.01, D.regenerative())
    for fq in CHECK_FREQS:
        ref = _reference_metrics(fq, "DOP853", rtol=1e-10, atol=1e-12)
        for col in ("peak_acc_mps2", "peak_force_n", "mean_pog_w"):
            errs[f"{col}@{fq:g}Hz"] = abs(fast.loc[fq, col] / ref[col] - 1.0)
    errs = {k: float(v) for k, v in errs.items()}
    out["max_rel_err"] = max(errs.values())
    out["rel_err_detail"] = errs

    def road():
        run = rs.simulate(city, D.regenerative(), 50.0, 60.0)
        assert len(run.df) > 0

    out["road_case_s"] = _median_time(road)


    car = vehicles.thesis_car("full")
    rs.simulate(city, D.regenerative(), 50.0, 1.0, vehicle=car)

    def full_car():
        run = rs.simulate(city, D.regenerative(), 50.0, 60.0, vehicle=car)
        assert len(run.df) > 0

    out["full_car_road_case_s"] = _median_time(full_car)

    switched = D.regenerative("discontinuous_asymmetric", "voltage_switched")
    rs.sine_sweep(SINE_FREQS[:4], 0.01, switched)
    # the two sweeps in turn, each ratio from one pair (the sine sweep alone was timed a minute earlier)
    pairs = _paired_times(lambda: rs.sine_sweep(SINE_FREQS, 0.01, D.regenerative()),
                          lambda: rs.sine_sweep(SINE_FREQS, 0.01, switched))
    out["switched_sweep_s"] = statistics.median(b for _, b in pairs)
    out["switched_over_feasible"] = statistics.median(b / a for a, b in pairs)
    out["switched_over_feasible_pairs"] = pairs
    one = rs.SineRoad(0.01, 1.0)
    out["switched_peak_trans_default"] = float(rs.simulate(one, switched, None, 20.0).metrics()["acc_trans"])
    out["switched_peak_trans_fine"] = float(rs.simulate(one, switched, None, 20.0, dt_s=1e-4).metrics()["acc_trans"])

    roads = [rs.city_road(), rs.offroad_road()]
    names = ["conventional", "discontinuous_asymmetric", "continuous_asymmetric", "continuous_symmetric"]
    speeds = [10, 20, 30, 40, 50, 60, 70, 80]
    rs.speed_sweep([80], roads[:1], names[:1])
    out["speed_sweep_s"] = _median_time(lambda: rs.speed_sweep(speeds, roads, names))
    out["speed_sweep_road_length_m"] = roads[0].length_m

    out.update(_sweep_keys())
    out.update(_unrolled_keys())


    panel = EnergyPanel(damper="fixed_re")
    values = iter([30.0, 50.0, 70.0, 90.0])

    def slide():
        panel.controls["re_ohm"].value = next(values)  # the observer runs the real callback

    slide()  # warm-up
    out["widget_update_s"] = _median_time(slide)
    out["panel_update_detail"] = _panel_moves()
    out["panel_update_max_s"] = max(m["update_s"] for m in out["panel_update_detail"])


    vpanel = VehiclePanel()
    speeds = iter([40.0, 60.0, 45.0, 55.0])

    def vslide():
        vpanel.controls["speed_kmh"].value = next(speeds)

    vslide()  # warm-up
    out["vehicle_panel_update_s"] = _median_time(vslide)

    t = time.perf_counter()
    with tempfile.TemporaryDirectory() as d:
        res = subprocess.run([sys.executable, "-m", "regen_suspension.workflow.batch", "--out", d, "-p", "speed_kmh", "-5"],
                             capture_output=True, text=True)
    out["bad_parameter_exit_s"] = time.perf_counter() - t
    if res.returncode != 2:
        raise RuntimeError(f"bad parameter was not refused: rc {res.returncode}, {res.stderr}")


    tracemalloc.start()
    t = time.perf_counter()
    try:
        rs.simulate(rs.SineRoad(0.01, 1e6), D.conventional())
        raise RuntimeError("a 1 MHz sine was not refused")
    except rs.ParameterError:
        out["guard_refusal_s"] = time.perf_counter() - t
    out["guard_refusal_peak_mb"] = tracemalloc.get_traced_memory()[1] / 1e6
    tracemalloc.stop()
    out["peak_rss_mb"] = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0
    out["targets"] = {k: f"{op} {v:g}" for k, (op, v) in TARGETS.items()}
    out["met"] = {k: bool(out[k] <= v if op == "<=" else out[k] >= v) for k, (op, v) in TARGETS.items()}
    out["cpu_count"] = os.cpu_count()
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description="simulation-core benchmark")
    ap.add_argument("--out", default="runs/bench.json")
    args = ap.parse_args(argv)
    res = run_benchmark()
    path = Path(args.out)
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(res, indent=2) + "\n")
    print(f"{'key':24s} {'value':>12s}  target   met")
    for k in ("sine_sweep_s", "baseline_s_per_case", "speedup_vs_solve_ivp", "max_rel_err", "road_case_s",
              "full_car_road_case_s", "switched_sweep_s", "switched_over_feasible", "speed_sweep_s", "widget_update_s", "panel_update_max_s", "bad_parameter_exit_s", "guard_refusal_s",
              "guard_refusal_peak_mb", "warmup_s", "peak_rss_mb", "library_sweep_points_per_s",
              "library_sweep_integrate_s", "ns_per_rk4_step_per_core", "dask_vs_serial_ratio", "papermill_overhead_s_per_case",
              "papermill_overhead_s_per_case_4_workers", "papermill_compute_s_per_case", "vehicle_panel_update_s", "unrolled_speedup", "road_metrics_pass_speedup"):
        tgt = res["targets"].get(k, "measured")
        met = res["met"].get(k, "")
        print(f"{k:24s} {res[k]:12.4g}  {tgt:8s} {met}")
    print(f"wrote {path}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
