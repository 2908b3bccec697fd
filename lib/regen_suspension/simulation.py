"""Running the models: one scenario, batches, and the time step.

The integrator (:mod:`regen_suspension.integrator`) is the classical fixed-step 4th-order
Runge-Kutta method, compiled with numba and run over a batch of cases in parallel (one case per
thread). It integrates a rigid body on any number of wheels
(:func:`regen_suspension.model.evaluate_body`): the quarter car is one body coordinate on one
wheel, the half and full cars (:mod:`regen_suspension.vehicles`) two and three coordinates on two
and four wheels. The main loop runs unrolled for each of these shapes
(:mod:`regen_suspension.unrolled`, written from one template with the generic loop's operations,
so bit-identical to it). Road inputs are sampled on the half-step grid, so the RK4 stages see the
exact input. The method was chosen for its accuracy per cost on this smooth-but-kinked system;
the benchmark (``make bench``) sets it against ``solve_ivp`` DOP853 at rtol 1e-10 and reports the
error.

Step selection (:func:`choose_dt`): the step is the smallest of

* ``dt_max_s`` (default 1 ms);
* ``0.5 / |lambda_max|``, with lambda_max the fastest eigenvalue of the model
  linearised at the damper's steepest slope (and the coil's R/L_e when the
  inductance is on), so that every mode is resolved well inside RK4's
  stability limit of 2.78;
* ``1 / (10 f_in)``, 10 steps per period of the highest input frequency
  (the input is sampled exactly at the RK4 stages; halving the step from
  there changes no road metric by more than 2e-4).

A step given by the user is checked against the same limits and rejected
with a message that names it.
"""
from __future__ import annotations

import math
import warnings
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field

import numba
import numpy as np
import pandas as pd

from . import _layout as L
from . import integrator, jit_cache, metrics, unrolled
from .circuit import power_split
from .dampers import Damper, as_damper, regenerative
from .integrator import DIVERGENCE_BOUND, N_WHEEL_CH
from .linear_model import fastest_rate
from .model import N_STATE, STATE_LAYOUT, pack_params
from .parameters import (CircuitParams, GeneratorParams, ParameterError, VehicleParams, check_positive,
                         as_circuit, thesis_generator, thesis_vehicle)
from .roads import Road, SineRoad

DT_MAX_S = 1e-3
STEPS_PER_PERIOD = 10  # input samples fall on the RK4 stages exactly; see the module docstring
STABILITY_LIMIT = 0.5  # |lambda| dt allowed (RK4 is stable to 2.78; 0.5 keeps it accurate)
#: Highest input frequency a case may have, Hz (``max_input_hz`` of :func:`simulate`). The random roads
#: stop at 10 cycles/m, i.e. 500 Hz at 180 km/h; the lumped two-mass model with a point-contact tyre has
#: no meaning far above its 9 Hz wheel hop (tyre belt modes start near 80-100 Hz), and an input above
#: this would only make the step rule (10 steps per period) ask for millions of steps.
MAX_INPUT_HZ = 500.0
#: Largest memory one case may need, MB (``max_memory_mb`` of :func:`simulate`): estimated before anything
#: is allocated, from the number of steps, the recorded samples and the road samples.
MAX_MEMORY_MB = 2000.0

#: recorded channels, in kernel order, with units
CHANNELS = (
    ("xs_m", "sprung-mass displacement, m (down +)"),
    ("vs_mps", "sprung-mass velocity, m/s"),
    ("as_mps2", "sprung-mass acceleration, m/s^2"),
    ("xu_m", "unsprung-mass displacement, m (down +)"),
    ("vu_mps", "unsprung-mass velocity, m/s"),
    ("au_mps2", "unsprung-mass acceleration, m/s^2"),
    ("force_n", "damper force, N (compression +)"),
    ("target_n", "target force of the Re controller, N"),
    ("tyre_n", "total tyre force, N (>= 0)"),
    ("current_a", "coil current, A"),
    ("re_ohm", "external resistance Re, ohm"),
    ("mode", "circuit mode: -1 passive, 0 shunt (A-C), 1 charging (A-B)"),
    ("road_m", "road displacement xo, m (down +; elevation is -xo)"),
    ("road_mps", "road rate dxo/dt, m/s"),
)
N_CH = len(CHANNELS)
BYTES_PER_RECORD = 8 * (2 * N_CH + 12)  # the kernel's buffer, Run's copy of it and 12 derived channels


class SimulationError(RuntimeError):
    """A run diverged; the message names the case and the time."""


# --------------------------------------------------------------- cases


@dataclass
class Case:
    """One prepared scenario of any model: parameters, step, roads and bookkeeping.

    The kernel integrates a rigid body of ``n_body`` coordinates on the wheels of ``wheel_params``;
    the quarter car is one coordinate on one wheel, and its fields after ``info`` take their
    defaults from ``p`` and ``road``. A half or full car (:func:`prepare_case` with a
    :class:`~regen_suspension.vehicles.VehicleModel`) sets them all, its ``model`` and its
    ``run_type``. The roads are sampled only when the case runs (:meth:`inputs`), so a sweep never
    holds the input samples of more cases than one batch.
    """

    p: np.ndarray  #: the (first) wheel's parameter vector (:func:`~regen_suspension.model.pack_params`)
    dt_s: float
    n_steps: int
    road: Road  #: the road (a half or full car: its left track)
    speed_mps: float
    y0: np.ndarray
    rec_start: int
    stride: int
    info: dict = field(default_factory=dict)
    wheel_params: np.ndarray = None  #: ``(n_wheels, N_PARAMS)``, one row per wheel
    geometry: np.ndarray = None  #: ``(n_wheels, 4)``: each wheel's ``[1, x_m, y_m]`` and its input delay, s
    inv_mass: np.ndarray = None  #: 1/M of each body coordinate (1/kg, 1/(kg m^2)), padded to 3
    n_body: int = 1  #: body coordinates: 1 (quarter car), 2 (half car) or 3 (full car)
    roads: tuple = ()  #: the road under each wheel
    model: object = None  #: the half or full car (None: the quarter car of ``info['_vehicle']``)
    state_layout: tuple = STATE_LAYOUT  #: names (with units) of the kernel's state, in order
    run_type: type = None  #: the class of its result: :class:`Run` unless given
    copy_result: bool = True  #: :func:`simulate` copies a quarter car's channels; a vehicle run keeps its buffer

    def __post_init__(self):
        if self.wheel_params is None:
            self.wheel_params = self.p.reshape(1, -1)
        if self.geometry is None:
            self.geometry = np.array([[1.0, 0.0, 0.0, 0.0]])
        bounce = np.asarray(self.geometry)[:, 0]
        if not np.all(bounce == 1.0):  # evaluate_body and the unrolled kernels take it as 1, not multiply by it
            raise ParameterError(f"geometry[:, 0] = {bounce.tolist()}: must be 1 for every wheel (the bounce "
                                 "coordinate moves each wheel's point one for one; rows are [1, x_m, y_m, delay_s])")
        if self.inv_mass is None:
            self.inv_mass = np.array([self.p[L.INV_MS], 0.0, 0.0])
        if not self.roads:
            self.roads = (self.road,)
        if self.run_type is None:
            self.run_type = Run

    def inputs(self):
        """Road displacement and rate under each wheel on the half-step grid (2 n_steps + 1 samples a wheel)."""
        if len(self.roads) == 1:
            return self.roads[0].sample(self.speed_mps, self.dt_s, self.n_steps)
        parts = [r.sample(self.speed_mps, self.dt_s, self.n_steps) for r in self.roads]
        return np.concatenate([x for x, _ in parts]), np.concatenate([v for _, v in parts])

    @property
    def sine(self) -> np.ndarray:
        """(amplitude, omega) for a sine road generated inside the kernel, else (0, 0)."""
        if isinstance(self.road, SineRoad):
            return np.array([self.road.amplitude_m, 2 * math.pi * self.road.frequency_hz])
        return np.zeros(2)

    def result(self, records: np.ndarray, copy: bool = True):
        """The run of this case's records: a :class:`Run`, or the ``run_type`` of a half or full car."""
        return self.run_type(self, records, copy)

    @property
    def width(self) -> int:
        """Recorded channels per sample: 3 per body coordinate and 11 per wheel."""
        return 3 * self.n_body + N_WHEEL_CH * self.wheel_params.shape[0]

    @property
    def n_records(self) -> int:
        if self.rec_start > self.n_steps:
            return 0
        return (self.n_steps - self.rec_start) // self.stride + 1


def damper_max_slope(damper: Damper, generator: GeneratorParams, circuit: CircuitParams) -> float:
    """Steepest dF/dZdot the damper can show, N s/m (for the step choice)."""
    k2 = generator.motor_constant**2
    if damper.kind == L.KIND_FIXED_RE:
        return k2 / (generator.coil_resistance_ohm + damper.re_ohm)
    slope = damper.law.max_slope()
    if damper.is_electrical:  # the controller cannot exceed the short-circuit damping k^2/Rc
        slope = min(slope, k2 / generator.coil_resistance_ohm)
    return slope


def electrical_rate(damper: Damper, generator: GeneratorParams, circuit: CircuitParams) -> float:
    """Largest R/L_e of the coil circuit, 1/s (0 without inductance)."""
    if not (damper.is_electrical and generator.inductance):
        return 0.0
    le = generator.inductance_h
    k2 = generator.motor_constant**2
    if damper.kind == L.KIND_FIXED_RE:
        re_max = damper.re_ohm
    else:
        re_max = k2 / damper.law.min_secant() - generator.coil_resistance_ohm
    return (generator.coil_resistance_ohm + max(re_max, 0.0) + circuit.battery_resistance_ohm) / le


def choose_dt(vehicle, damper, generator, circuit, f_input_hz, dt_s=None, dt_max_s=DT_MAX_S, case=""):
    """Time step for a case, or check a given one. See the module docstring.

    Raises
    ------
    ParameterError
        If ``dt_s`` is given and too coarse for the fastest mode or the input.
    """
    lam = fastest_rate(vehicle, damper_max_slope(damper, generator, circuit) + 0.0,
                       electrical_rate(damper, generator, circuit))
    return step_for_rate(lam, f_input_hz, dt_s, dt_max_s, case)


def step_for_rate(lam: float, f_input_hz: float, dt_s=None, dt_max_s: float = DT_MAX_S, case: str = "") -> float:
    """The step rule of every model, from its fastest linearised rate ``lam`` (1/s) and its input frequency (Hz).

    The smallest of ``dt_max_s``, ``STABILITY_LIMIT / lam`` and ``1 / (STEPS_PER_PERIOD f_input_hz)``;
    or ``dt_s`` checked against the last two (ParameterError names the limit it breaks).
    """
    dt_stab = STABILITY_LIMIT / lam
    dt_in = 1.0 / (STEPS_PER_PERIOD * f_input_hz) if f_input_hz > 0 else math.inf
    where = f" ({case})" if case else ""
    if dt_s is None:
        return min(dt_max_s, dt_stab, dt_in)
    dt = check_positive("dt_s", dt_s, "time step, s")
    if dt > dt_stab * (1 + 1e-12):
        raise ParameterError(
            f"dt_s = {dt:g}{where}: too coarse for the fastest mode (|lambda| = {lam:.4g} 1/s); "
            f"must be <= {STABILITY_LIMIT}/|lambda| = {dt_stab:.4g} s")
    if dt > dt_in * (1 + 1e-12):
        raise ParameterError(
            f"input frequency {f_input_hz:.4g} Hz{where} is above what dt_s = {dt:g} resolves: "
            f"must be <= 1/({STEPS_PER_PERIOD} dt_s) = {1 / (STEPS_PER_PERIOD * dt):.4g} Hz")
    return dt


def step_count(duration_s: float, dt: float) -> int:
    """Steps of ``dt`` in ``duration_s``: the nearest whole number, or one fewer where that would overshoot."""
    n_steps = int(round(duration_s / dt))
    if abs(n_steps * dt - duration_s) > 1e-9 * duration_s:
        n_steps = int(math.floor(duration_s / dt + 1e-9))
    return n_steps


def recording(dt: float, n_steps: int, record_from_s: float = 0.0, stride: int = 1, record_dt_s=None):
    """``(rec_start, stride, n_records)``: record from ``record_from_s`` on, every ``stride`` steps, or at most
    every ``record_dt_s`` seconds (the stride is raised where the step is finer). Checked and named."""
    rec_start = int(math.ceil(check_positive("record_from_s", record_from_s, "s", allow_zero=True) / dt - 1e-9))
    stride = int(stride)
    if stride < 1:
        raise ParameterError(f"stride = {stride}: must be an integer >= 1")
    if record_dt_s is not None:  # record at most every record_dt_s: the step can be much finer
        stride = max(stride, int(check_positive("record_dt_s", record_dt_s, "recording interval, s") / dt + 1e-9))
    n_rec = 0 if rec_start > n_steps else (n_steps - rec_start) // stride + 1
    return rec_start, stride, n_rec


def check_input_frequency(f_in_hz: float, label: str, max_input_hz: float = MAX_INPUT_HZ, measured: bool = False) -> None:
    """Raise :class:`ParameterError` when an input frequency (Hz) is above ``max_input_hz``."""
    f_lim = check_positive("max_input_hz", max_input_hz, "highest input frequency allowed, Hz")
    if f_in_hz > f_lim:
        raise ParameterError(
            f"input frequency {f_in_hz:.4g} Hz ({label}) is above max_input_hz = {f_lim:g} Hz, the highest the "
            f"quarter-car model represents (a lumped two-mass model with a point-contact tyre)"
            + ("; resample the profile coarser (read_profile_csv(spacing_m=...)) or drive slower" if measured else ""))


def estimated_memory_mb(n_steps: int, n_records: int, road: Road, speed_mps: float, dt_s: float) -> float:
    """Memory one case needs, MB: its recorded samples, the road input and the road's profile."""
    nbytes = n_records * BYTES_PER_RECORD
    if not isinstance(road, SineRoad):  # a sine is generated inside the kernel
        nbytes += (2 * n_steps + 1) * 16  # xo, vo on the half-step grid
        if hasattr(road, "_points_for"):
            nbytes += road._points_for(speed_mps, dt_s) * 48  # profile h, dh, their periodic copies, FFT work
    return nbytes / 1e6


def check_size(label: str, n_steps: int, dt_s: float, n_records: int, need_mb: float, max_memory_mb: float) -> None:
    """Raise :class:`ParameterError`, with the numbers, when a case needs more than ``max_memory_mb``."""
    limit = check_positive("max_memory_mb", max_memory_mb, "memory limit of one case, MB")
    if need_mb > limit:
        raise ParameterError(
            f"case '{label}' needs about {need_mb:,.0f} MB ({n_steps:,} steps of {dt_s:.3g} s, {n_records:,} "
            f"recorded samples): more than max_memory_mb = {limit:g}; shorten duration_s, record less "
            f"(record_from_s, stride) or raise max_memory_mb")


def refuse_strings(**values) -> None:
    """Raise :class:`ParameterError` naming the first of ``values`` that is a string (every model's guard)."""
    for key, value in values.items():
        if isinstance(value, (str, bytes)):
            raise ParameterError(f"{key} = {value!r}: must be a number, not a string")


def prepare_case(road: Road, damper: Damper | None = None, speed_kmh: float | None = None, duration_s: float | None = None,
                 vehicle: VehicleParams | None = None, generator: GeneratorParams | None = None,
                 circuit: CircuitParams | None = None, dt_s: float | None = None, record_from_s: float = 0.0,
                 stride: int = 1, name: str = "", max_input_hz: float = MAX_INPUT_HZ,
                 max_memory_mb: float = MAX_MEMORY_MB, record_dt_s: float | None = None,
                 dt_max_s: float = DT_MAX_S, **vehicle_kw) -> Case:
    """Build one case of any model (validated, size checked) without running it.

    ``vehicle``: the quarter car's :class:`~regen_suspension.parameters.VehicleParams` (Table 2.3 by
    default), or a half or full car (:class:`~regen_suspension.vehicles.VehicleModel`, whose case
    this returns; it also takes ``coherence`` and ``right_phase_rad``, and one damper per wheel).

    Raises :class:`ParameterError` for an input frequency above ``max_input_hz`` (Hz) and for a case
    whose estimated memory exceeds ``max_memory_mb`` (MB), before anything large is allocated.
    """
    if hasattr(vehicle, "prepare_case"):  # a half or full car prepares its own case, with the same guards
        return vehicle.prepare_case(road, damper, speed_kmh, duration_s, generator=generator, circuit=circuit,
                                    dt_s=dt_s, record_from_s=record_from_s, stride=stride, name=name,
                                    max_input_hz=max_input_hz, max_memory_mb=max_memory_mb, record_dt_s=record_dt_s,
                                    dt_max_s=dt_max_s, **vehicle_kw)
    if vehicle_kw:
        raise ParameterError(f"{sorted(vehicle_kw)} given for the quarter car: they apply to a half or full car "
                             "(vehicle = rs.vehicle_preset(...)), or are misspelt")
    if not isinstance(road, Road):
        hint = " (road and damper swapped?)" if isinstance(road, (Damper, str)) else ""
        shown = f"{type(road).__name__} {road.name!r}" if isinstance(road, Damper) else repr(road)
        raise ParameterError(f"road = {shown}: must be a road, e.g. rs.city_road() or rs.SineRoad(0.01, 1.5){hint}")
    vehicle = vehicle or thesis_vehicle()
    damper = regenerative() if damper is None else as_damper(damper)
    generator = generator or thesis_generator()
    circuit = as_circuit(circuit)
    refuse_strings(speed_kmh=speed_kmh, duration_s=duration_s, dt_s=dt_s)
    if isinstance(road, SineRoad):
        v = 0.0 if speed_kmh is None else check_positive("speed_kmh", speed_kmh, "vehicle speed, km/h") / 3.6
        if duration_s is None:
            duration_s = 20.0
    else:
        if speed_kmh is None:
            raise ParameterError(f"speed_kmh = None: a {road.name} road needs a vehicle speed in km/h (> 0)")
        v = check_positive("speed_kmh", speed_kmh, "vehicle speed, km/h") / 3.6
        if duration_s is None:
            duration_s = road.length_m / v
    duration_s = check_positive("duration_s", duration_s, "simulated time, s")
    label = name or f"{damper.name} on {road.name}" + (f" at {speed_kmh:g} km/h" if speed_kmh else "")
    f_in = road.max_input_frequency_hz(v)
    check_input_frequency(f_in, label, max_input_hz, measured=hasattr(road, "distance_m"))
    dt = choose_dt(vehicle, damper, generator, circuit, f_in, dt_s,
                   check_positive("dt_max_s", dt_max_s, "largest time step, s"), case=label)
    if not isinstance(road, SineRoad):
        dt = road.adjust_dt(v, dt)
    n_steps = step_count(duration_s, dt)
    p = pack_params(vehicle, damper, generator, circuit)
    rec_start, stride, n_rec = recording(dt, n_steps, record_from_s, stride, record_dt_s)
    # before the road is sampled or any buffer allocated
    check_size(label, n_steps, dt, n_rec, estimated_memory_mb(n_steps, n_rec, road, v, dt), max_memory_mb)
    y0 = np.zeros(N_STATE)
    if not isinstance(road, SineRoad):
        # start resting on the road, moving with it: no artificial start transient
        xo0, vo0 = road.sample(v, dt, 0)
        y0[0] = y0[2] = xo0[0]
        y0[1] = y0[3] = vo0[0]
    info = {"case": label, "speed_kmh": speed_kmh, "duration_s": n_steps * dt, "dt_s": dt,
            **road.describe(), **damper.describe(), **{f"vehicle_{k}": x for k, x in vehicle.as_dict().items()},
            "flux_density_t": generator.flux_density_t, "inductance": generator.inductance,
            "charging": circuit.charging}
    return Case(p, dt, n_steps, road, v, y0, rec_start, stride,
                info | {"_vehicle": vehicle, "_damper": damper, "_generator": generator, "_circuit": circuit})


def run_cases(cases: list[Case], memory_mb: float = 100.0, generic: bool = False):
    """Run cases in parallel batches whose records fit in ``memory_mb``.

    Yields ``(index, records, status)`` in order; ``status`` is -1 for a
    finished run or the step at which the run diverged. ``records`` is a view
    into a buffer that the next batch reuses: copy it to keep it.
    """
    for batch in run_batches(cases, memory_mb, generic):
        yield from batch


def run_batches(cases: list[Case], memory_mb: float = 100.0, generic: bool = False):
    """:func:`run_cases` a batch at a time: yields lists of ``(index, records, status)``.

    The records of a batch stay valid until the next batch is asked for. ``generic=True`` runs every
    shape on the generic array kernel instead of its unrolled loop (bit-identical, slower: for tests
    and the benchmark).
    """
    sizes = [c.n_records * c.width for c in cases]  # float64 values per case
    cap = max(max(sizes, default=0), int(memory_mb * 1e6 / 8))
    buf = np.empty(min(cap, sum(sizes)))
    i = 0
    while i < len(cases):
        j, used = i, 0
        while j < len(cases) and used + sizes[j] <= cap:
            used += sizes[j]
            j += 1
        chunk = cases[i:j]
        packed = pack_cases(chunk)
        widths = packed[-1]
        out_off = np.zeros(len(chunk) + 1, np.int64)
        out_off[1:] = np.cumsum(sizes[i:j])
        out = buf[: out_off[-1]]
        status = np.full(len(chunk), -1, np.int64)
        run_loops(chunk, packed, out_off, out, status, generic)
        batch = []
        for q in range(len(chunk)):
            rows = out[out_off[q]:out_off[q + 1]].reshape(-1, int(widths[q]))
            if status[q] >= 0:  # rows after the divergence were never written
                rows[:] = np.nan
            batch.append((i + q, rows, int(status[q])))
        yield batch
        i = j


def pack_cases(chunk: list[Case]) -> tuple:
    """The cases' arrays as :func:`loop_args` takes them, in their order: ``(params, geos, inv_ms, nbs,
    wheel_off, dts, n_steps, road_span, xo_all, vo_all, sines, y0_all, y_off, rec_start, stride, widths)``.

    Case c's wheels are rows ``wheel_off[c]:wheel_off[c + 1]`` of ``params`` and ``geos``, its road inputs
    ``xo_all[road_span[c, 0]:road_span[c, 1]]`` (none for a sine, which the kernel generates), its start state
    ``y0_all[y_off[c]:y_off[c + 1]]``. Cases on the same roads at the same speed and step (a sweep's dampers)
    share one copy of their inputs (:func:`input_key`): the library grid's 64 cases hold 2, not 64.
    """
    wheel_p = [c.wheel_params for c in chunk]
    wheel_off = np.zeros(len(chunk) + 1, np.int64)
    wheel_off[1:] = np.cumsum([x.shape[0] for x in wheel_p])
    road_span = np.zeros((len(chunk), 2), np.int64)  # each wheel's inputs on the half-step grid; none for a sine
    first: dict = {}
    size = 0
    for q, c in enumerate(chunk):
        if isinstance(c.road, SineRoad):
            road_span[q] = size, size
            continue
        key = input_key(c)
        if key in first:  # the same inputs as an earlier case: its span
            road_span[q] = road_span[first[key]]
            continue
        first[key] = q
        road_span[q] = size, size + c.wheel_params.shape[0] * (2 * c.n_steps + 1)
        size = road_span[q, 1]
    xo_all, vo_all = np.empty(size), np.empty(size)
    for q in first.values():  # filled in place: one set of inputs at a time beside the batch's
        a, b = road_span[q]
        xo_all[a:b], vo_all[a:b] = chunk[q].inputs()
    y_off = np.zeros(len(chunk) + 1, np.int64)
    y_off[1:] = np.cumsum([c.y0.size for c in chunk])
    return (np.concatenate(wheel_p), np.concatenate([c.geometry for c in chunk]),
            np.stack([c.inv_mass for c in chunk]), np.array([c.n_body for c in chunk], np.int64), wheel_off,
            np.array([c.dt_s for c in chunk]), np.array([c.n_steps for c in chunk], np.int64), road_span, xo_all,
            vo_all, np.stack([c.sine for c in chunk]), np.concatenate([c.y0 for c in chunk]), y_off,
            np.array([c.rec_start for c in chunk], np.int64), np.array([c.stride for c in chunk], np.int64),
            np.array([c.width for c in chunk], np.int64))


def input_key(case: Case) -> tuple:
    """What a road case's inputs (:meth:`Case.inputs`) follow from: its roads, speed, step and steps.

    A road that cannot be hashed (a measured profile holds its arrays) is known by its identity, which is
    unique among the live cases this key compares.
    """
    try:
        hash(case.roads)
        roads = case.roads
    except TypeError:
        roads = tuple(id(r) for r in case.roads)
    return roads, case.speed_mps, case.dt_s, case.n_steps


def loop_args(packed: tuple, c: int, out: np.ndarray) -> tuple:
    """Case c's arguments to its loop (:func:`~regen_suspension.integrator.run_one`, or its shape's
    ``run_<nb>_<nw>``), from :func:`pack_cases`' arrays, recording into ``out``.

    The loop leaves the state after its last step in the case's slice of ``y0_all``, so the next
    call goes on from it (:mod:`regen_suspension.streamed` integrates a chunk of steps at a time).
    """
    (params, geos, inv_ms, nbs, wheel_off, dts, n_steps, road_span, xo_all, vo_all, sines, y0_all, y_off, rec_start,
     stride, widths) = packed
    wa, wb = wheel_off[c], wheel_off[c + 1]
    a, b = road_span[c]
    y = y0_all[y_off[c]:y_off[c + 1]]
    return (params[wa:wb], np.ascontiguousarray(geos[wa:wb, :3]), inv_ms[c], nbs[c], dts[c], n_steps[c], xo_all[a:b],
            vo_all[a:b], sines[c], np.ascontiguousarray(geos[wa:wb, 3]), y, rec_start[c], stride[c], out, widths[c], y)


def loop_of(case_shape: tuple, generic: bool = False):
    """The loop a case of shape ``(n_body, n_wheels)`` runs on: its unrolled loop, else the generic kernel."""
    return integrator.run_one if generic else unrolled.runs().get(case_shape, integrator.run_one)


def ensure_loop(run, args: tuple) -> None:
    """Compile or load ``run`` for a case's :func:`loop_args` under the keyed folder's lock, taking no step."""
    p, geo, inv_m, nb, dt, _, _, _, sine, shifts, y, _, stride, _, width, _ = args
    x0 = np.zeros(p.shape[0])
    jit_cache.ensure_compiled(run, p, geo, inv_m, nb, dt, 0, x0, x0, sine, shifts, y.copy(), 1, stride,
                              np.empty(int(width)), width, y.copy())


def run_loops(chunk: list[Case], packed: tuple, out_off: np.ndarray, out: np.ndarray, status: np.ndarray,
              generic: bool = False) -> None:
    """Run the cases ``chunk`` (packed by :func:`pack_cases`) to their ends, recording into ``out``.

    One Python thread per core (``numba.get_num_threads()``) takes the cases one at a time, longest
    first, and runs each on its loop (:func:`loop_of`), which holds no GIL: no core waits for a static
    share of another's. ``status[c]``: -1, or the step at which case c diverged. The results do not
    depend on which thread ran a case (tested). Each loop is compiled or loaded first, under the
    keyed folder's lock (:func:`ensure_loop`), so threads never compile.
    """
    shapes = [(c.n_body, c.wheel_params.shape[0]) for c in chunk]
    for q in {sh: q for q, sh in enumerate(shapes)}.values():
        ensure_loop(loop_of(shapes[q], generic), loop_args(packed, q, out[out_off[q]:out_off[q + 1]]))

    def one(c):
        status[c] = loop_of(shapes[c], generic)(*loop_args(packed, c, out[out_off[c]:out_off[c + 1]]))

    costs = np.array([c.n_steps * c.wheel_params.shape[0] for c in chunk], float)
    order = np.argsort(-costs, kind="stable")
    threads = max(1, min(numba.get_num_threads(), len(chunk)))
    if threads == 1:
        for c in order:
            one(c)
        return
    with ThreadPoolExecutor(threads) as pool:
        list(pool.map(one, order))  # list: raises what a case raised


def divergence_message(case: Case, step: int) -> str:
    return (f"case '{case.info['case']}' diverged at t = {step * case.dt_s:.6g} s "
            f"(|state| > {DIVERGENCE_BOUND:g} or not finite) with dt_s = {case.dt_s:g}")


# ----------------------------------------------------------------- results


class Run:
    """Result of one scenario: the quarter car's, and the base of every model's run.

    Every run has ``case``, ``params``, ``t``, ``dt_s``, ``df``, ``wheels`` with :meth:`corner` (each
    wheel as a quarter-car run), :meth:`body_kinetic_j`, :meth:`energy_balance` and :meth:`metrics`;
    a half or full car's is a :class:`~regen_suspension.vehicles.VehicleRun`.

    Attributes
    ----------
    df : pandas.DataFrame
        Time-indexed (``t_s``) channels; ``regen_suspension.CHANNEL_DOCS``
        gives every column's meaning and unit. Built on first access.
    t : ndarray
        Sample times, s.
    cols : dict of ndarray
        The same channels as plain arrays.
    params : dict
        Every parameter that produced the run.
    """

    def __init__(self, case: Case, records: np.ndarray, copy: bool = True):
        self.case = case
        self.params = {k: v for k, v in case.info.items() if not k.startswith("_")}
        self.t = (case.rec_start + np.arange(records.shape[0]) * case.stride) * case.dt_s
        self._df = None
        self._load(records, copy)

    def _load(self, records: np.ndarray, copy: bool) -> None:
        """The quarter car's channels (a half or full car's run keeps its records instead)."""
        case = self.case
        self.vehicle = case.info["_vehicle"]
        self.damper = case.info["_damper"]
        self.generator = case.info["_generator"]
        self.circuit = case.info["_circuit"]
        #: the kernel's records, one row of :data:`CHANNELS` per sample (what the road metrics' compiled pass reads)
        self.quarter_records = records.copy() if copy else records
        self._cols = None

    @property
    def cols(self) -> dict:
        """The channels as plain arrays (built on first access)."""
        if self._cols is None:
            self._cols = self._columns(self.quarter_records)
        return self._cols

    def _columns(self, rec):
        """The channels of records ``rec``: views of its columns (copied in ``_load`` if asked), and the derived ones."""
        cols = {name: rec[:, q] for q, (name, _) in enumerate(CHANNELS)}
        cols["mode"] = cols["mode"].astype(np.int8)
        cols["z_m"] = cols["xs_m"] - cols["xu_m"]
        cols["zdot_mps"] = cols["vs_mps"] - cols["vu_mps"]
        cols["tyre_dyn_n"] = cols["tyre_n"] - self.vehicle.static_tyre_load_n
        cols["pod_w"] = cols["force_n"] * cols["zdot_mps"]
        if self.damper.is_electrical:
            cols["ein_v"] = self.generator.motor_constant * cols["zdot_mps"]
            cols.update(power_split(cols["ein_v"], cols["current_a"], cols["re_ohm"], cols["mode"], self.circuit,
                                    self.generator))
        else:
            for k in ("current_a", "re_ohm", "target_n"):
                cols[k] = np.full(self.t.size, np.nan)
        return cols

    @property
    def df(self) -> pd.DataFrame:
        if self._df is None:
            self._df = pd.DataFrame(self.cols, index=pd.Index(self.t, name="t_s"), copy=False)
        return self._df

    @property
    def dt_s(self) -> float:
        """Interval between recorded samples, s."""
        return self.case.dt_s * self.case.stride

    def window(self, t_from_s: float, t_to_s: float | None = None) -> dict:
        """The channels (arrays) for ``t_from_s <= t <= t_to_s``."""
        i0, i1 = self._window_index(t_from_s, t_to_s)
        return {k: v[i0:i1] for k, v in self.cols.items()}

    def _window_index(self, t_from_s: float, t_to_s: float | None) -> tuple[int, int]:
        eps = 0.25 * self.case.dt_s
        i0 = int(np.searchsorted(self.t, t_from_s - eps))
        i1 = self.t.size if t_to_s is None else int(np.searchsorted(self.t, t_to_s + eps))
        return i0, i1

    #: the quarter car's one wheel (a half or full car's :class:`~regen_suspension.vehicles.VehicleRun` has more)
    wheels = ("",)

    def corner(self, wheel: str = "") -> "Run":
        """Wheel ``wheel`` as a quarter-car run: the quarter car is its own one corner."""
        if wheel != "":
            raise ParameterError(f"wheel = {wheel!r}: the quarter car has one wheel, ''")
        return self

    def body_kinetic_j(self) -> np.ndarray:
        """Kinetic energy of the body (the sprung mass) at every sample, J."""
        return 0.5 * self.vehicle.ms_kg * self.cols["vs_mps"] ** 2

    def energy_balance(self) -> dict:
        """:func:`regen_suspension.metrics.energy_balance` of this run."""
        return metrics.energy_balance(self)

    def metrics(self, **kw) -> pd.Series:
        """Metrics of this run: steady-state sine metrics or random-road metrics."""
        if self.params.get("road") == "sine":
            return metrics.sine_metrics(self, **kw)
        return metrics.road_metrics(self, **kw)

    def __repr__(self):
        return f"{type(self).__name__}({self.params['case']!r}, {self.t.size} samples, dt={self.case.dt_s:g} s)"


def simulate(road: Road, damper: Damper | None = None, speed_kmh: float | None = None, duration_s: float | None = None,
             *, vehicle=None, generator=None, circuit=None, dt_s=None, record_from_s=0.0, stride=1, name="",
             max_input_hz: float = MAX_INPUT_HZ, max_memory_mb: float = MAX_MEMORY_MB,
             record_dt_s: float | None = None, **vehicle_kw) -> Run:
    """Run one scenario of any model and return its run (time-indexed DataFrame in ``.df``).

    The quarter car gives a :class:`Run`; a half or full car (``vehicle`` a
    :class:`~regen_suspension.vehicles.VehicleModel`) its
    :class:`~regen_suspension.vehicles.VehicleRun`, whose ``corner(wheel)`` is each wheel's
    quarter-car :class:`Run` (the quarter car's ``corner("")`` is itself).

    Parameters
    ----------
    road : Road
        :class:`~regen_suspension.roads.SineRoad`, a random road or a measured one.
    damper : Damper, optional
        Default: the continuous asymmetric regenerative damper, feasible policy.
    speed_kmh : float
        Vehicle speed in km/h (> 0); needed for random and measured roads.
    duration_s : float, optional
        Simulated time, s. Default: 20 s for a sine, the road length / speed otherwise.
    vehicle, generator, circuit : optional
        Parameter objects; the thesis's by default. ``vehicle`` may be a half or full car; it then
        also takes ``coherence`` and ``right_phase_rad`` (:func:`prepare_case`).
    dt_s : float, optional
        Time step, s; chosen automatically by default (:func:`choose_dt`).
    record_from_s, stride : optional
        Record from this time on, every ``stride`` steps.
    record_dt_s : float, optional
        Record at most every ``record_dt_s`` seconds (raises the stride where the step is finer).
    max_input_hz : float
        Highest input frequency accepted, Hz (default :data:`MAX_INPUT_HZ`, 500 Hz).
    max_memory_mb : float
        Largest estimated memory of the case, MB (default :data:`MAX_MEMORY_MB`); checked before
        anything is allocated.

    Raises
    ------
    ParameterError
        Bad input (names the parameter, the value and what is allowed), an input frequency above
        ``max_input_hz`` or a case larger than ``max_memory_mb``.
    SimulationError
        The run diverged (names the case and the time).
    """
    case = prepare_case(road, damper, speed_kmh, duration_s, vehicle, generator, circuit, dt_s, record_from_s, stride, name,
                        max_input_hz, max_memory_mb, record_dt_s, **vehicle_kw)
    return run_all([case], memory_mb=1e9, copy=case.copy_result)[0]


def run_all(cases: list, memory_mb: float = 100.0, copy: bool = True) -> list:
    """Run prepared cases of any models in parallel batches: each case's run, in order.

    Raises :class:`SimulationError` naming the first case that diverged (:func:`run_many` records
    failures instead). ``copy=False`` only where the batch's buffer is not reused (one batch).
    """
    runs = [None] * len(cases)
    for idx, rec, status in run_cases(list(cases), memory_mb):
        if status >= 0:
            raise SimulationError(divergence_message(cases[idx], status))
        runs[idx] = cases[idx].result(rec, copy)
    return runs


def run_many(cases: list[Case], metric_fn, errors: str = "record", reduced: dict | None = None,
             stacklevel: int = 3) -> pd.DataFrame:
    """Run prepared cases and return one metrics row per case.

    A case that fails keeps its row, with NaN metrics and the message in
    column ``error``; finished cases are never lost. ``errors="raise"``
    raises after all cases have run instead (the message lists the failures).
    ``reduced``: ``{index: its metrics, or the exception it raised}`` of cases already reduced without their
    records (:func:`regen_suspension.streamed.run_metrics`): their rows are built the same way, and they are
    not run again. ``stacklevel``: the warning's, as :func:`warnings.warn` takes it (3: the caller's caller).
    """
    if errors not in ("record", "raise"):
        raise ParameterError(f"errors = {errors!r}: must be 'record' or 'raise'")

    rows = [None] * len(cases)
    failures = []

    def row(c, m, diverged: bool = False):  # a case's row from its metrics, or the exception it raised
        base = {k: v for k, v in c.info.items() if not k.startswith("_")}
        if diverged:
            return base | {"error": str(m)}, str(m)
        if isinstance(m, Exception):
            msg = f"case '{c.info['case']}': metrics failed: {m}"
            return base | {"error": msg}, msg
        return base | (m.to_dict() if isinstance(m, pd.Series) else dict(m)) | {"error": ""}, None  # dict(Series): 5x slower

    def one(item):
        idx, rec, status = item
        c = todo[idx]
        if status >= 0:
            return idx, *row(c, divergence_message(c, status), diverged=True)
        try:
            m = metric_fn(c.result(rec, copy=False))  # consumed before the buffer is reused
        except Exception as exc:  # a metric that cannot be computed must not lose the sweep
            m = exc
        return idx, *row(c, m)

    reduced = reduced or {}
    for i, m in sorted(reduced.items()):  # a reduction's SimulationError is the run's divergence
        rows[i], msg = row(cases[i], m, diverged=isinstance(m, SimulationError))
        if msg:
            failures.append((i, msg))
    where = [i for i in range(len(cases)) if i not in reduced]
    todo = [cases[i] for i in where]
    # the metrics' compiled loops, FFTs and array arithmetic release the GIL: a batch's cases share the cores
    with ThreadPoolExecutor(max(1, numba.get_num_threads())) as pool:
        for batch in run_batches(todo):
            for idx, r, msg in pool.map(one, batch):  # every case of the batch done before the buffer is reused
                rows[where[idx]] = r
                if msg:
                    failures.append((where[idx], msg))
    df = pd.DataFrame(rows)
    failures = [msg for _i, msg in sorted(failures)]  # in the cases' order, whichever way each ran
    if failures:
        warnings.warn(f"{len(failures)} of {len(cases)} cases failed: " + "; ".join(failures[:3]), RuntimeWarning,
                      stacklevel=stacklevel)
        if errors == "raise":
            raise SimulationError("; ".join(failures))
    return df

