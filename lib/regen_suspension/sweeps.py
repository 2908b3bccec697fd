"""Sweeps: sine frequency sweeps and speed sweeps, one DataFrame row per case.

Both run every case through the batched compiled integrator. A case that
fails keeps its row with the message in column ``error``; finished cases are
never lost. The sweep's DataFrame index is the swept parameter, and the
parameters of each case are columns of its row.
"""
from __future__ import annotations

import dataclasses
import functools
import hashlib
import itertools
import json
import math
import pickle
import sys
import warnings
from concurrent.futures import ProcessPoolExecutor, as_completed
from pathlib import Path

import numba
import numpy as np
import pandas as pd

from . import vehicles as VH
from .dampers import Damper, as_damper, regenerative
from .dampers import damper as damper_by_name
from .integrator import THREADING_LAYER
from .metrics import road_metrics, sine_metrics
from .parameters import (CIRCUITS, GeneratorParams, ParameterError, VehicleParams, check_positive, circuit_named,
                         thesis_generator, thesis_vehicle)
from .paths import cache_dir, cached_pickle, source_key, write_atomic
from .roads import DEFAULT_STAND_IN, Road, SineRoad, city_road, offroad_road
from . import streamed
from .simulation import DT_MAX_S, SimulationError, prepare_case, run_many
from .tracks import check_coherence
from .vehicles import KINDS, PRESETS, SIZINGS


SETTLE_S = 12.0  # sine: transient allowance before the measuring window (body mode decays ~1/(zeta w) < 1.5 s)


WINDOW_S = 1.0  # steady-state metrics over whole periods spanning at least this long (and at least one period)


def sine_duration_s(frequency_hz: float, min_duration_s: float = 20.0, window_s: float = WINDOW_S,
                    settle_s: float = SETTLE_S) -> float:
    """Simulated time of a sine case: at least ``min_duration_s``, and settle + a window of whole periods."""
    period = 1.0 / frequency_hz
    periods = max(1, math.ceil(window_s / period))
    return max(min_duration_s, settle_s + periods * period)


def sine_sweep(freqs_hz, amplitude_m: float = 0.01, damper: Damper | str | None = None, *, vehicle=None,
               generator=None, circuit=None, dt_s=None, min_duration_s: float = 20.0, errors: str = "record",
               cache: bool = False) -> pd.DataFrame:
    """Steady-state sine response over frequency (thesis section 3.2).

    Parameters
    ----------
    freqs_hz : array_like
        Frequencies, Hz (> 0).
    amplitude_m : float
        Road elevation amplitude, m.
    damper : Damper or name
        Default: continuous asymmetric regenerative damper, feasible policy.
    cache : bool
        Keep the result on disk and return it when the same sweep is asked for again, as
        :func:`speed_sweep` does (the key holds every input and the package's source).

    Returns
    -------
    DataFrame indexed by ``freq_hz`` with the columns of
    :func:`regen_suspension.metrics.sine_metrics`, the case parameters and
    ``error``.
    """
    freqs = np.atleast_1d(np.asarray(freqs_hz, float))
    if cache:
        d = as_damper(damper) if damper is not None else regenerative()
        kw = dict(vehicle=vehicle, generator=generator, circuit=circuit, dt_s=dt_s, min_duration_s=min_duration_s,
                  errors=errors)
        return _through_cache("sine-sweep", (freqs, amplitude_m, d, sorted(kw.items())),
                              lambda: sine_sweep(freqs, amplitude_m, d, cache=False, **kw))
    cases = sine_cases(freqs, amplitude_m, damper, vehicle=vehicle, generator=generator, circuit=circuit, dt_s=dt_s,
                       min_duration_s=min_duration_s)
    df = run_many(cases, sine_metrics, errors)
    df.index = pd.Index(freqs, name="freq_hz")
    return df


def sine_cases(freqs_hz, amplitude_m: float = 0.01, damper: Damper | str | None = None, *, vehicle=None,
               generator=None, circuit=None, dt_s=None, min_duration_s: float = 20.0,
               settle_s: float = SETTLE_S, dt_max_s: float | None = None) -> list:
    """The prepared cases of :func:`sine_sweep` (one per frequency), recording only the steady window.

    ``settle_s`` (s) is left for the transient before the window; the sweeps keep the default 12 s.
    ``dt_max_s`` caps the automatic step (default :data:`regen_suspension.simulation.DT_MAX_S`).
    """
    d = as_damper(damper) if damper is not None else regenerative()
    freqs = np.atleast_1d(np.asarray(freqs_hz, float))
    if freqs.size == 0:
        raise ParameterError("freqs_hz = []: give at least one frequency in Hz")
    cases = []
    for f in freqs:
        f = check_positive("freqs_hz", f, "sine frequency, Hz")
        dur = sine_duration_s(f, min_duration_s, settle_s=check_positive("settle_s", settle_s, "settling time, s"))
        period = 1.0 / f
        window = max(1, math.ceil(WINDOW_S / period)) * period
        cases.append(prepare_case(SineRoad(amplitude_m, f), d, None, dur, vehicle, generator, circuit, dt_s,
                                  record_from_s=max(0.0, dur - window - 0.01), name=f"{d.name}, {f:g} Hz",
                                  dt_max_s=DT_MAX_S if dt_max_s is None else dt_max_s))
    return cases


def speed_sweep(speeds_kmh, roads, dampers, *, vehicle=None, generator=None, circuit=None, dt_s=None,
                settle_s: float = 2.0, record_dt_s: float = 1e-3, errors: str = "record",
                cache: bool = False) -> pd.DataFrame:
    """Random-road metrics over speed, for each road and damper (chapters 3 and 4).

    Every case drives the full length of its road, so every speed sees the
    same road.

    Parameters
    ----------
    speeds_kmh : array_like
        Speeds, km/h (> 0).
    roads : Road or list of Road
    dampers : Damper, name, or list of them
    vehicle : VehicleParams, optional
        The quarter car (Table 2.3 by default); a half or full car is refused (:func:`grid_sweep` sweeps them).
    record_dt_s : float
        Metrics are computed from samples at most this far apart (s); the
        integrator's own step is finer at high speed. 1 ms resolves the PSDs
        to 500 Hz, well above the 90 Hz of the thesis's figures.
    cache : bool
        Keep the result under ``runs/.cache`` (:func:`~regen_suspension.paths.cache_dir`) and
        return it when the same sweep is asked for again: the key is every input's full repr
        (roads, dampers, vehicle, generator, circuit, speeds, steps) and the package's source and
        data (:func:`~regen_suspension.paths.source_key`). A sweep with a failed case is not kept.

    Returns
    -------
    DataFrame with a (road, damper, speed_kmh) MultiIndex and the columns of
    :func:`regen_suspension.metrics.road_metrics`, the case parameters and
    ``error``.
    """
    roads = [roads] if isinstance(roads, Road) else list(roads)
    dampers = [dampers] if isinstance(dampers, (Damper, str)) else list(dampers)
    speeds = [check_positive("speeds_kmh", s, "vehicle speed, km/h") for s in np.atleast_1d(speeds_kmh)]
    check_positive("record_dt_s", record_dt_s, "recording interval, s")
    if hasattr(vehicle, "prepare_case"):  # its runs have no quarter car's channels for road_metrics
        raise ParameterError(f"vehicle = a {vehicle.kind} car: speed_sweep runs the quarter car (a VehicleParams, "
                             "e.g. rs.thesis_vehicle()); sweep a half or full car with rs.grid_sweep, whose points "
                             "take model='half' or 'full'")
    dampers = [as_damper(dd) for dd in dampers]
    if cache:
        kw = dict(vehicle=vehicle, generator=generator, circuit=circuit, dt_s=dt_s, settle_s=settle_s,
                  record_dt_s=record_dt_s, errors=errors)
        return _through_cache("speed-sweep", (speeds, roads, dampers, sorted(kw.items())),
                              lambda: speed_sweep(speeds, roads, dampers, cache=False, **kw))
    cases, keys, order = [], [], []
    for ir, r in enumerate(roads):
        for js, s in enumerate(speeds):  # dampers innermost: consecutive cases share the road samples
            for kd, d in enumerate(dampers):
                c = prepare_case(r, d, s, None, vehicle, generator, circuit, dt_s, record_dt_s=record_dt_s)
                cases.append(c)
                keys.append((r.name, damper_label(d), s))
                order.append((ir, kd, js))
    df = road_table(cases, settle_s, errors)
    df.index = pd.MultiIndex.from_tuples(keys, names=["road_name", "damper_name", "speed_kmh"])
    return df.iloc[sorted(range(len(order)), key=order.__getitem__)]


def road_table(cases: list, settle_s: float = 2.0, errors: str = "record") -> pd.DataFrame:
    """``run_many(cases, lambda run: road_metrics(run, settle_s), errors)``, the quarter cars reduced as they run.

    A quarter car's road case is reduced while it integrates, its Wk weighted from its window's body acceleration
    (:func:`regen_suspension.streamed.run_metrics` with ``spectral_wk=True``): its metrics are its recorded run's
    to the bit (``tests/test_streamed.py``), without the 112 bytes a step of its records. Every other case (a sine,
    a half or full car) runs recorded. The rows, their messages and the warning are :func:`run_many`'s.
    """
    quarter = [i for i, c in enumerate(cases) if streamed.streamable(c) and streamed.keeps_acc(c)]
    got = streamed.run_metrics([cases[i] for i in quarter], settle_s, spectral_wk=True) if quarter else []
    return run_many(cases, lambda run: road_metrics(run, settle_s), errors, reduced=dict(zip(quarter, got)),
                    stacklevel=4)


def input_key(inputs) -> str:
    """Key of a cached result: the package's source key and the full repr of ``inputs``.

    numpy arrays inside are written out in full, every float with the digits that identify it
    (numpy's default repr elides long arrays and rounds to 8 digits: two different measured
    profiles could share a key).
    """
    with np.printoptions(threshold=sys.maxsize, floatmode="unique"):
        text = repr(inputs)
    return hashlib.sha256(f"{source_key()}|{text}".encode()).hexdigest()[:20]


def kept(kind: str, inputs, compute, keep=lambda result: True):
    """``compute()``, kept as ``<cache_dir>/<kind>-<key>.pkl`` (:func:`input_key` of ``inputs``) when ``keep(result)``."""
    return cached_pickle(cache_dir() / f"{kind}-{input_key(inputs)}.pkl", compute, keep=keep)


def _through_cache(kind: str, inputs, compute) -> pd.DataFrame:
    """:func:`kept`; a frame with a failed case is not kept."""
    return kept(kind, inputs, compute, keep=lambda df: bool((df["error"] == "").all()))


def damper_label(d: Damper) -> str:
    """Row label of a damper: its name, with the policy when it is not the default, or its fixed Re."""
    if d.name == "fixed_re":
        return f"fixed_re {d.re_ohm:g} ohm"
    if d.is_electrical and d.policy != "feasible":
        return f"{d.name} ({d.policy})"
    return d.name


def curve(table: pd.DataFrame, road_name: str, damper_name: str) -> pd.DataFrame:
    """The rows of a :func:`speed_sweep` result for one road and one damper, indexed by speed_kmh."""
    roads = table.index.get_level_values("road_name")
    names = table.index.get_level_values("damper_name")
    sel = (roads == road_name) & (names == damper_name)
    if not sel.any():
        raise ParameterError(f"road_name = {road_name!r}, damper_name = {damper_name!r}: not in this sweep; "
                             f"it has {sorted(set(zip(roads, names)))}")
    out = table[sel].copy()
    out.index = pd.Index(table.index.get_level_values("speed_kmh")[sel], name="speed_kmh")
    return out


# ------------------------------------------------------------ grid sweeps

#: the scenario inputs a grid point may set, with their defaults (None: the model's own default)
POINT_DEFAULTS = {
    "road": "city",  # "city" or "offroad" (the stand-in roads of regen_suspension.roads)
    "speed_kmh": None,  # required
    "road_factor": 1.0,
    "stand_in": None,  # roads.DEFAULT_STAND_IN
    "seed": None,  # the stand-in's own seed
    "length_m": None,  # the stand-in's full length
    "damper": "continuous_asymmetric",
    "policy": "feasible",  # of the target-law dampers (None in the rows of the others)
    "re_ohm": None,  # required by the fixed_re damper (None in the rows of the others)
    "circuit": "bridge",  # the harvesting circuit: one of parameters.CIRCUITS ("bridge", "converter")
}
ROADS = ("city", "offroad")
#: the vehicle a grid point drives, with defaults; set only when a point names one of them, so a
#: quarter-car grid's rows (and checkpoints) are what they were before vehicles existed
VEHICLE_DEFAULTS = {
    "model": "quarter",  # "quarter", "half" or "full" (regen_suspension.vehicles)
    "preset": "thesis_car",  # a preset of regen_suspension.vehicles.PRESETS
    "coherence": "isotropic",  # left/right tracks of the full car (None for the quarter and half car)
    "sizing": "units",  # generator sizing for the preset (regen_suspension.vehicles.sized_circuit)
    "seat_fraction": None,  # half and full car: the seat along the wheelbase, 0 rear axle - 1 front (None: the preset's)
}


@functools.cache
def _model_fields() -> dict:
    """{field name: "VehicleParams", "GeneratorParams" or "circuit"} of the model parameters a point may set
    (the circuit's fields: those of every circuit of :data:`~regen_suspension.parameters.CIRCUITS`)."""
    out = {f.name: cls.__name__ for cls in (VehicleParams, GeneratorParams) for f in dataclasses.fields(cls)}
    return out | {f.name: "circuit" for cls in CIRCUITS.values() for f in dataclasses.fields(cls)}


def grid_points(grid) -> list[dict]:
    """The points of a grid: a dict of lists is their product (scalars are held fixed); a list of such
    dicts is the union of their products, in order. Every key is checked (:func:`check_point`).
    """
    grids = [grid] if isinstance(grid, dict) else list(grid)
    if not grids or not all(isinstance(g, dict) for g in grids):
        raise ParameterError(f"grid = {grid!r}: must be a dict of lists, or a list of such dicts")
    points = []
    for g in grids:
        keys = list(g)
        values = [v if isinstance(v, (list, tuple, np.ndarray, range)) else [v] for v in g.values()]
        for k, v in zip(keys, values):
            if len(v) == 0:
                raise ParameterError(f"grid[{k!r}] = []: give at least one value")
        for combo in itertools.product(*values):
            points.append(check_point({k: (v.item() if isinstance(v, np.generic) else v) for k, v in zip(keys, combo)}))
    return points


def check_point(point: dict) -> dict:
    """A grid point with every default filled in; a ParameterError names an unknown key."""
    fields = _model_fields()
    unknown = sorted(set(point) - set(POINT_DEFAULTS) - set(VEHICLE_DEFAULTS) - set(fields))
    if unknown:
        raise ParameterError(f"grid key(s) {unknown} unknown: a point may set {sorted(POINT_DEFAULTS)}, the vehicle "
                             f"{sorted(VEHICLE_DEFAULTS)} and the model parameters {sorted(fields)}")
    if point.get("speed_kmh") is None:
        raise ParameterError(f"speed_kmh missing in grid point {point}: every point needs a speed in km/h (> 0)")
    if point.get("road", "city") not in ROADS:
        raise ParameterError(f"road = {point['road']!r}: must be one of {ROADS}")
    out = POINT_DEFAULTS | point
    if out["circuit"] not in CIRCUITS:
        raise ParameterError(f"circuit = {out['circuit']!r}: must be one of {tuple(CIRCUITS)}")
    own = {f.name for f in dataclasses.fields(CIRCUITS[out["circuit"]])}
    foreign = sorted(k for k, cls in fields.items() if cls == "circuit" and k in point and k not in own)
    if foreign:
        raise ParameterError(f"{foreign} set with circuit = {out['circuit']!r}: not parameters of that circuit "
                             f"(its parameters: {sorted(own)})")
    if set(point) & set(VEHICLE_DEFAULTS):
        out = _check_vehicle(VEHICLE_DEFAULTS | out, fields)
    if out["damper"] in ("conventional", "fixed_re", "linear"):  # no controller: the policy does not apply
        out["policy"] = None
    if out["damper"] != "fixed_re":
        out["re_ohm"] = None  # set by the controller (or no generator)
    return out


def _check_vehicle(out: dict, fields: dict) -> dict:
    if out["model"] not in KINDS:
        raise ParameterError(f"model = {out['model']!r}: must be one of {KINDS}")
    if out["preset"] not in PRESETS:
        raise ParameterError(f"preset = {out['preset']!r}: must be one of {tuple(PRESETS)}")
    if out["sizing"] not in SIZINGS:
        raise ParameterError(f"sizing = {out['sizing']!r}: must be one of {SIZINGS}")
    if out["model"] == "full":
        check_coherence(out["coherence"])
    else:
        out["coherence"] = None  # one track: the quarter car, and the half car's one side
    if out["seat_fraction"] is not None:
        if out["model"] == "quarter":
            raise ParameterError(f"seat_fraction = {out['seat_fraction']!r} set with model = 'quarter': the quarter car "
                                 "has no seat position; set model 'half' or 'full'")
        VH.vehicle_preset(out["preset"], out["model"]).with_seat_at(out["seat_fraction"])  # checked here, named
    quarter_only = sorted(k for k, cls in fields.items() if cls == "VehicleParams" and k in out)
    if out["model"] != "quarter" and quarter_only:
        raise ParameterError(f"{quarter_only} set with model = {out['model']!r}: the quarter car's parameters apply "
                             "to model 'quarter'; a half or full car takes its corners from its preset")
    return out


def point_case(point: dict, record_dt_s: float = 1e-3):
    """The prepared case of one grid point (validated): a quarter-car Case or a vehicle's."""
    pt = check_point(point)
    stand_in = pt["stand_in"] or DEFAULT_STAND_IN
    make = city_road if pt["road"] == "city" else (lambda f, n, s, si: offroad_road(n, s, si).scaled(f))
    road = make(pt["road_factor"], pt["length_m"], pt["seed"], stand_in)
    model = {"VehicleParams": {}, "GeneratorParams": {}, "circuit": {}}
    for k, cls in _model_fields().items():
        if k in pt:
            model[cls][k] = pt[k]
    kind, preset = pt.get("model", "quarter"), pt.get("preset", "thesis_car")
    gen, circ = thesis_generator(**model["GeneratorParams"]), circuit_named(pt["circuit"], **model["circuit"])
    policy = pt["policy"] or "feasible"
    if kind == "quarter" and preset == "thesis_car":  # the thesis's quarter car, as before vehicles existed
        d = damper_by_name(pt["damper"], policy, pt["re_ohm"])
        return prepare_case(road, d, pt["speed_kmh"], None, thesis_vehicle(**model["VehicleParams"]), gen, circ,
                            record_dt_s=record_dt_s)
    sizing = pt.get("sizing", "units")
    if kind == "quarter":
        v = VH.preset_quarter(preset).replace(**model["VehicleParams"])
        g, c, _n = VH.sized_circuit(v, gen, circ, sizing)
        return prepare_case(road, VH.vehicle_damper(v, pt["damper"], policy, pt["re_ohm"]), pt["speed_kmh"], None, v,
                            g, c, record_dt_s=record_dt_s)
    m = VH.vehicle_preset(preset, kind)
    if pt["seat_fraction"] is not None:
        m = m.with_seat_at(pt["seat_fraction"])
    g, c, _n = VH.sized_circuit(m, gen, circ, sizing)
    return prepare_case(road, VH.vehicle_damper(m, pt["damper"], policy, pt["re_ohm"]), pt["speed_kmh"], None, vehicle=m,
                        generator=g, circuit=c, coherence=pt["coherence"] or "isotropic", record_dt_s=record_dt_s)


def run_points(points: list[dict], settle_s: float = 2.0, record_dt_s: float = 1e-3, energy: bool = True,
               numba_threads: int | None = None) -> list[dict]:
    """Run grid points in this process on the batched integrator: one row (dict) per point.

    A point that cannot be built or run keeps its row with the message in ``error``. This is the
    task an executor runs on a chunk; ``numba_threads`` sets the compiled integrator's threads for
    this call (1 in executor workers, where the executor provides the parallelism).
    """
    if numba_threads is not None:
        numba.set_num_threads(max(1, min(int(numba_threads), numba.config.NUMBA_NUM_THREADS)))
    rows: list = [None] * len(points)
    cases, where = [], []
    for i, pt in enumerate(points):
        try:
            cases.append(point_case(pt, record_dt_s))
            where.append(i)
        except Exception as exc:  # a bad point must not lose the chunk
            rows[i] = dict(pt) | {"error": f"{type(exc).__name__}: {exc}"}
    if cases:  # reduced while they integrate: no point's records are kept (regen_suspension.streamed)
        for i, c, m in zip(where, cases, streamed.run_metrics(cases, settle_s, energy)):
            row = dict(points[i]) | {"dt_s": c.info["dt_s"], "duration_s": c.info["duration_s"]}
            if isinstance(m, SimulationError):
                rows[i] = row | {"error": str(m)}
            elif isinstance(m, Exception):
                rows[i] = row | {"error": f"case '{c.info['case']}': metrics failed: {m}"}
            else:
                rows[i] = row | m.to_dict() | {"error": ""}  # not dict(m): a Series' items one by one, 5x slower
    return rows


def _chunk_key(points: list[dict], options: dict, source: str) -> str:
    """Name of a chunk's checkpoint: its points, the options and ``source`` (:func:`~regen_suspension.paths.source_key`)."""
    text = json.dumps({"points": points, "options": options, "source": source}, sort_keys=True, default=repr)
    return hashlib.sha256(text.encode()).hexdigest()[:20]


def _write_atomic_pickle(obj, path) -> None:
    write_atomic(path, pickle.dumps(obj, protocol=pickle.HIGHEST_PROTOCOL))


def _is_dask_executor(executor) -> bool:
    return type(executor).__module__.startswith("distributed")


def _check_executor(executor) -> None:
    """Refuse a process pool that forks after the compiled integrator's OpenMP threads started."""
    if isinstance(executor, ProcessPoolExecutor):
        ctx = getattr(executor, "_mp_context", None)
        method = ctx.get_start_method() if ctx is not None else "fork"
        if method == "fork" and THREADING_LAYER in ("omp", "threadsafe"):
            raise ParameterError(
                "executor = ProcessPoolExecutor with the 'fork' start method: GNU OpenMP (numba's threading "
                "layer here) is not fork-safe, and a forked worker can hang; use "
                "ProcessPoolExecutor(mp_context=multiprocessing.get_context('spawn'))")


def grid_sweep(grid, *, executor=None, chunk_size: int | None = None, checkpoint=None, progress: bool = True,
               settle_s: float = 2.0, record_dt_s: float = 1e-3, energy: bool = True) -> pd.DataFrame:
    """Random-road metrics over a grid of scenario inputs: one DataFrame row per point.

    Parameters
    ----------
    grid : dict or list of dict
        ``{input: list of values}`` (their product; a scalar is held fixed), or a list of such dicts
        (the union of their products). Inputs: :data:`POINT_DEFAULTS` (road, speed, road factor,
        stand-in, seed, length, damper, policy, fixed Re), the vehicle (:data:`VEHICLE_DEFAULTS`:
        model "quarter", "half" or "full", preset, left/right coherence; the dampers' laws are scaled
        and the generator sized per preset) and any field of
        :class:`~regen_suspension.parameters.VehicleParams`, ``GeneratorParams`` (``flux_density_t``
        is B) and the circuit's (``circuit``: "bridge", :class:`~regen_suspension.parameters.CircuitParams`,
        or "converter", :class:`~regen_suspension.parameters.ConverterParams`, with its ``efficiency``).
    executor : concurrent.futures.Executor, optional
        Default: in this process, on the batched compiled integrator. Otherwise chunks of points are
        submitted to it: a ``ProcessPoolExecutor`` (with the 'spawn' start method), or a Dask
        cluster's (:func:`regen_suspension.workflow.dask_workers.dask_executor`). Results are bit-identical whatever runs them.
    chunk_size : int, optional
        Points per task (and per checkpoint file). Default 32: about a second of work, far above a
        task's overhead on any executor.
    checkpoint : path, optional
        Folder in which every finished chunk is stored (atomically); a rerun of the same grid and
        options loads them instead of running them again.
    progress : bool
        A progress bar (tqdm) over points, with ETA.

    Returns
    -------
    DataFrame, one row per point in grid order: the point's inputs (defaults filled in), the columns
    of :func:`~regen_suspension.metrics.road_metrics`, ``dt_s``, ``duration_s`` and ``error``
    (empty when the point ran). A point that fails keeps its row; a chunk whose task fails (a lost
    worker) records the error in each of its rows, and the others go on.
    """
    from tqdm.auto import tqdm

    points = grid_points(grid)
    size = 32 if chunk_size is None else int(chunk_size)
    if size < 1:
        raise ParameterError(f"chunk_size = {chunk_size!r}: must be an integer >= 1")
    check_positive("settle_s", settle_s, "settling time, s", allow_zero=True)
    check_positive("record_dt_s", record_dt_s, "recording interval, s")
    options = {"settle_s": float(settle_s), "record_dt_s": float(record_dt_s), "energy": bool(energy)}
    chunks = [points[i:i + size] for i in range(0, len(points), size)]
    folder = None if checkpoint is None else Path(checkpoint)
    if folder is not None:
        folder.mkdir(parents=True, exist_ok=True)
    results: list = [None] * len(chunks)
    if folder is not None:
        source = source_key()  # the package's source and data, read once per sweep
    files = [None if folder is None else folder / f"chunk-{_chunk_key(c, options, source)}.pkl" for c in chunks]
    todo = []
    for i, f in enumerate(files):
        if f is not None and f.is_file():
            results[i] = pd.read_pickle(f)
        else:
            todo.append(i)
    bar = tqdm(total=len(points), initial=sum(len(chunks[i]) for i in range(len(chunks)) if results[i] is not None),
               unit="pt", desc="grid sweep", disable=not progress)

    def done(i, rows):
        results[i] = rows
        if files[i] is not None:
            _write_atomic_pickle(rows, files[i])
        bar.update(len(chunks[i]))

    try:
        if executor is None:
            for i in todo:
                done(i, run_points(chunks[i], **options))
        else:
            _check_executor(executor)
            extra = {"pure": False} if _is_dask_executor(executor) else {}  # random inputs: never deduplicate
            futures = {executor.submit(run_points, chunks[i], **options, numba_threads=1, **extra): i for i in todo}
            try:
                for fut in as_completed(futures):
                    i = futures[fut]
                    try:
                        rows = fut.result()
                    except Exception as exc:  # the task itself failed (a lost worker): keep the others
                        rows = [dict(pt) | {"error": f"task failed: {type(exc).__name__}: {exc}"} for pt in chunks[i]]
                        results[i] = rows  # not checkpointed: a rerun tries again
                        bar.update(len(chunks[i]))
                        continue
                    done(i, rows)
            except BaseException:
                for fut in futures:
                    fut.cancel()
                raise
    finally:
        bar.close()
    return _frame([row for rows in results for row in rows])


def _frame(rows: list[dict]) -> pd.DataFrame:
    """Rows in one column order whatever the chunks: the point's inputs, then the metrics by name, then error."""
    inputs = list(dict.fromkeys(k for r in rows for k in r
                                if k in POINT_DEFAULTS or k in VEHICLE_DEFAULTS or k in _model_fields()))
    rest = sorted({k for r in rows for k in r} - set(inputs) - {"error"})
    return pd.DataFrame(rows, columns=inputs + rest + ["error"])


# ------------------------------------------------------- notebook headline numbers

#: the road metrics a chapter notebook writes to its ``metrics_path`` for each road
HEADLINE_KEYS = ("rms_acc_mps2", "wk_rms_acc_mps2", "dlc", "liftoff_fraction", "mean_pog_w", "rms_pog_w",
                 "mean_pob_w", "rms_pob_w", "efficiency_rms", "efficiency_mean", "energy_wh_per_km")
#: compared with the conventional damper (relative difference) in the headline numbers
HEADLINE_RIDE = ("rms_acc_mps2", "wk_rms_acc_mps2", "dlc")


def headline_metrics(roads: dict, damper, speed_kmh: float, *, generator=None) -> dict:
    """A flat dict of headline numbers: ``damper`` at ``speed_kmh`` on each road of ``{tag: road}``.

    Keys ``<tag>_<metric>`` for every :data:`HEADLINE_KEYS` metric (None where the damper has no
    such number, as the conventional damper has no generator power), and
    ``<tag>_<metric>_rel_conventional`` = damper / conventional - 1 for the ride metrics of
    :data:`HEADLINE_RIDE`. The runs are the cases :func:`speed_sweep` runs, so the numbers equal the
    notebooks' speed sweeps at the same speed to the last bit.
    """
    d = as_damper(damper)
    ref = as_damper("conventional")
    table = speed_sweep([speed_kmh], list(roads.values()), [d] if d.name == "conventional" else [d, ref],
                        generator=generator)
    out = {"speed_kmh": float(speed_kmh), "damper": damper_label(d)}
    for tag, road in roads.items():
        row = curve(table, road.name, damper_label(d)).iloc[0]
        base = curve(table, road.name, damper_label(ref)).iloc[0]
        if row.get("error"):
            out[f"{tag}_error"] = row["error"]
        for k in HEADLINE_KEYS:
            v = row.get(k)
            out[f"{tag}_{k}"] = None if v is None or v != v else float(v)
        for k in HEADLINE_RIDE:
            out[f"{tag}_{k}_rel_conventional"] = float(row[k] / base[k] - 1.0)
    return out
