"""Half car and full car: a rigid body on two or four wheels, each with its own damper.

Thesis section 5.3 recommends a half or full vehicle model (pitch and roll) and heavier vehicles.
The models here share the quarter car's physics and integrator: the body's generalised
coordinates and every wheel go through :func:`regen_suspension.model.evaluate_body`, which for one
coordinate on one wheel *is* the quarter car.

Coordinates (down +, about static equilibrium): bounce z (m) at the centre of mass, pitch theta
(rad, nose down +) and roll phi (rad, left side down +). The body point above a wheel at x (m,
forward of the centre of mass) and y (m, left of it) moves ``z + x theta + y phi``.

* **half car** (:attr:`VehicleModel.kind` ``"half"``): one side of the vehicle: half its sprung
  mass and pitch inertia on a front and a rear wheel (bounce, pitch, two wheel hops);
* **full car** (``"full"``): the whole body on four wheels FL, FR, RL, RR (bounce, pitch, roll,
  four wheel hops).

Each wheel is a corner with the quarter car's parameters (:class:`Axle`); its static sprung load
follows from the centre of mass: the front corners carry ``M b / L`` (half car) or ``M b / (2 L)``
(full car), with L = a + b.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field, fields, replace

import numpy as np
import pandas as pd

from . import simulation as S
from .dampers import as_damper, regenerative
from .dampers import damper as damper_by_name
from .linear_model import fastest_rate, state_matrices, wheel_delays_s
from .metrics import road_metrics, wd_weighting, weighted_rms
from .model import pack_params
from .parameters import (G_MPS2, ParameterError, VehicleParams, _Validated, as_circuit, check_finite, check_positive,
                         thesis_generator, thesis_vehicle)
from .roads import MeasuredRoad, RandomRoad, SineRoad
from .simulation import CHANNELS, Case, Run
from .tracks import TrackPair, check_coherence, wheel_roads


KINDS = ("quarter", "half", "full")
WHEELS = {"quarter": ("",), "half": ("f", "r"), "full": ("fl", "fr", "rl", "rr")}
BODY_COORDS = {"quarter": ("z",), "half": ("z", "theta"), "full": ("z", "theta", "phi")}
#: the body coordinates' names in the recorded channels, with units of displacement
BODY_UNITS = {"z": "m", "theta": "rad", "phi": "rad"}


@dataclass(frozen=True)
class Axle(_Validated):
    """One corner's suspension and tyre: the quarter car's parameters without its sprung mass."""

    mu_kg: float = 40.0  #: unsprung mass per wheel, kg
    ks_n_per_m: float = 16_000.0  #: suspension spring rate, N/m
    kt_n_per_m: float = 120_000.0  #: tyre stiffness, N/m
    ct_ns_per_m: float = 200.0  #: tyre damping, N s/m

    _POSITIVE = {"mu_kg": "unsprung mass, kg", "ks_n_per_m": "suspension stiffness, N/m",
                 "kt_n_per_m": "tyre stiffness, N/m"}
    _NONNEG = {"ct_ns_per_m": "tyre damping, N s/m"}

    def corner(self, sprung_kg: float, g_mps2: float = G_MPS2) -> VehicleParams:
        """The quarter car of this corner with static sprung load ``sprung_kg``."""
        return VehicleParams(sprung_kg, self.mu_kg, self.ks_n_per_m, self.kt_n_per_m, self.ct_ns_per_m, g_mps2)


@dataclass(frozen=True)
class VehicleModel(_Validated):
    """A half or full car (see the module docstring for coordinates and signs).

    Parameters
    ----------
    kind : {"half", "full"}
    body_mass_kg : float
        Sprung mass on the model's wheels, kg (half car: half the vehicle's).
    pitch_inertia_kgm2 : float
        About the lateral axis through the centre of mass, kg m^2 (half car: half the vehicle's).
    roll_inertia_kgm2 : float
        About the longitudinal axis, kg m^2 (full car; ignored by the half car).
    a_m, b_m : float
        Centre of mass to the front and the rear axle, m.
    track_m : float
        Distance between the left and right wheels, m (full car; it also sets the left/right road
        coherence).
    front, rear : Axle
        Per-wheel suspension and tyre of each axle.
    seat_x_m, seat_y_m, seat_h_m : float
        Seat position: forward of and left of the centre of mass, and height above it (m). The
        seat's vertical acceleration is ``z'' + x theta'' + y phi''``; pitch and roll give it the
        horizontal accelerations ``h theta''`` (fore-aft) and ``h phi''`` (lateral).
    name : str
    """

    kind: str = "full"
    body_mass_kg: float = 960.0
    pitch_inertia_kgm2: float = 1451.52
    roll_inertia_kgm2: float = 432.0
    a_m: float = 1.2
    b_m: float = 1.4
    track_m: float = 1.5
    front: Axle = field(default_factory=Axle)
    rear: Axle = field(default_factory=Axle)
    seat_x_m: float = 0.3
    seat_y_m: float = 0.35
    seat_h_m: float = 0.5
    name: str = "vehicle"

    _POSITIVE = {"body_mass_kg": "sprung (body) mass, kg", "pitch_inertia_kgm2": "pitch inertia, kg m^2",
                 "roll_inertia_kgm2": "roll inertia, kg m^2", "a_m": "centre of mass to front axle, m",
                 "b_m": "centre of mass to rear axle, m", "track_m": "track width, m"}

    def __post_init__(self):
        if self.kind not in ("half", "full"):
            raise ParameterError(f"kind = {self.kind!r}: must be 'half' or 'full' (the quarter car is "
                                 "VehicleParams)")
        super().__post_init__()
        for nm in ("front", "rear"):
            if not isinstance(getattr(self, nm), Axle):
                raise ParameterError(f"{nm} = {getattr(self, nm)!r}: must be an Axle")
        sx = check_finite("seat_x_m", self.seat_x_m, "seat position forward of the centre of mass, m")
        sy = check_finite("seat_y_m", self.seat_y_m, "seat position left of the centre of mass, m")
        check_finite("seat_h_m", self.seat_h_m, "seat height above the centre of mass, m")
        if not -self.b_m <= sx <= self.a_m:
            raise ParameterError(f"seat_x_m = {sx:g}: the seat must be on the body, between the rear axle "
                                 f"(-b_m = {-self.b_m:g} m) and the front axle (a_m = {self.a_m:g} m)")
        half = 0.5 * self.track_m
        if self.kind == "full" and not -half <= sy <= half:
            raise ParameterError(f"seat_y_m = {sy:g}: the seat must be on the body, within the track "
                                 f"(|y| <= track_m/2 = {half:g} m)")

    # ------------------------------------------------------------ geometry

    @property
    def wheelbase_m(self) -> float:
        return self.a_m + self.b_m

    @property
    def wheels(self) -> tuple[str, ...]:
        """Wheel names: ``("f", "r")`` or ``("fl", "fr", "rl", "rr")``."""
        return WHEELS[self.kind]

    @property
    def n_body(self) -> int:
        return len(BODY_COORDS[self.kind])

    def positions(self) -> np.ndarray:
        """``(n_wheels, 2)``: every wheel's (x, y) from the centre of mass, m."""
        if self.kind == "half":
            return np.array([[self.a_m, 0.0], [-self.b_m, 0.0]])
        h = 0.5 * self.track_m
        return np.array([[self.a_m, h], [self.a_m, -h], [-self.b_m, h], [-self.b_m, -h]])

    def geometry(self) -> np.ndarray:
        """``(n_wheels, 3)``: the rows ``[1, x, y]`` that map the body coordinates to each wheel's point."""
        xy = self.positions()
        g = np.zeros((xy.shape[0], 3))
        g[:, 0] = 1.0
        g[:, 1] = xy[:, 0]
        if self.kind == "full":
            g[:, 2] = xy[:, 1]
        return g

    def inertias(self) -> np.ndarray:
        """Mass (kg) and inertias (kg m^2) of the body coordinates."""
        m = [self.body_mass_kg, self.pitch_inertia_kgm2, self.roll_inertia_kgm2]
        return np.array(m[: self.n_body])

    def sprung_shares_kg(self) -> np.ndarray:
        """Static sprung load on each wheel, kg (moment balance about the centre of mass)."""
        per_side = 1.0 if self.kind == "half" else 0.5
        front = self.body_mass_kg * self.b_m / self.wheelbase_m * per_side
        rear = self.body_mass_kg * self.a_m / self.wheelbase_m * per_side
        return np.array([front, rear] if self.kind == "half" else [front, front, rear, rear])

    def corners(self) -> tuple[VehicleParams, ...]:
        """The quarter car of every wheel, with its static sprung load."""
        axles = [self.front, self.rear] if self.kind == "half" else [self.front, self.front, self.rear, self.rear]
        return tuple(ax.corner(float(m)) for ax, m in zip(axles, self.sprung_shares_kg()))

    @property
    def total_mass_kg(self) -> float:
        """Sprung plus unsprung mass of the model, kg."""
        return float(self.body_mass_kg + sum(c.mu_kg for c in self.corners()))

    @property
    def dynamic_index(self) -> float:
        """Pitch dynamic index I_y / (M a b): 1 splits a linear half car into two quarter cars."""
        return self.pitch_inertia_kgm2 / (self.body_mass_kg * self.a_m * self.b_m)

    @property
    def roll_index(self) -> float:
        """Roll index I_x / (M (track/2)^2): 1 splits the left and right sides of a full car."""
        return self.roll_inertia_kgm2 / (self.body_mass_kg * (0.5 * self.track_m) ** 2)

    def seat_row(self) -> np.ndarray:
        """``[1, x, y]`` of the seat (vertical acceleration = this row times the body accelerations)."""
        return np.array([1.0, self.seat_x_m, self.seat_y_m if self.kind == "full" else 0.0])[: self.n_body]

    def with_seat(self, x_m: float | None = None, y_m: float | None = None, h_m: float | None = None):
        """Copy with the seat moved (checked to lie on the body)."""
        return replace(self, seat_x_m=self.seat_x_m if x_m is None else x_m,
                       seat_y_m=self.seat_y_m if y_m is None else y_m,
                       seat_h_m=self.seat_h_m if h_m is None else h_m)

    def with_seat_at(self, fraction: float) -> "VehicleModel":
        """Copy with the seat at ``fraction`` of the wheelbase from the rear axle (0: over it, 1: over the front)."""
        f = check_finite("seat_fraction", fraction, "seat position along the wheelbase, -")
        if not 0.0 <= f <= 1.0:
            raise ParameterError(f"seat_fraction = {f!r}: must be in [0, 1] (0 over the rear axle, 1 over the front)")
        return self.with_seat(x_m=-self.b_m + f * self.wheelbase_m)

    def prepare_case(self, road, damper=None, speed_kmh: float | None = None, duration_s: float | None = None, **kw):
        """This model's case: what :func:`regen_suspension.simulation.prepare_case` returns for it (:func:`prepare`)."""
        return prepare(self, road, damper, speed_kmh, duration_s, **kw)

    def as_dict(self) -> dict:
        d = {k: getattr(self, k) for k in ("kind", "name", "body_mass_kg", "pitch_inertia_kgm2", "roll_inertia_kgm2",
                                           "a_m", "b_m", "track_m", "seat_x_m", "seat_y_m", "seat_h_m")}
        for nm in ("front", "rear"):
            d.update({f"{nm}_{k}": v for k, v in getattr(self, nm).as_dict().items()})
        return d


# ------------------------------------------------------------- linear model


def modes(model: VehicleModel, c_ns_per_m) -> "pd.DataFrame":
    """Natural frequencies (Hz) and damping ratios of the linear model, with what dominates each mode.

    ``dominant`` is the coordinate with the largest share of the mode's kinetic energy: ``z``,
    ``theta``, ``phi`` (body modes) or a wheel (``hop_fl``, ...).
    """
    a, _, _ = state_matrices(model, c_ns_per_m)
    lam, vec = np.linalg.eig(a)
    nb = model.n_body
    names = list(BODY_COORDS[model.kind]) + [f"hop_{w}" for w in model.wheels]
    masses = np.concatenate([model.inertias(), [c.mu_kg for c in model.corners()]])
    rows = []
    for q in range(lam.size):
        if lam[q].imag < 0:
            continue
        wn = abs(lam[q])
        vel = vec[1::2, q]  # velocity entries of every coordinate
        energy = masses * np.abs(vel) ** 2
        rows.append({"freq_hz": wn / (2 * math.pi), "damping_ratio": -lam[q].real / wn,
                     "dominant": names[int(np.argmax(energy))],
                     "body_share": float(energy[:nb].sum() / energy.sum())})
    return pd.DataFrame(rows).sort_values("freq_hz").reset_index(drop=True)


# -------------------------------------------------------------- dampers


def scale_law(law, factor: float):
    """Copy of a damper law with every force coefficient (N, N s/m) multiplied by ``factor``."""
    f = check_positive("law_scale", factor, "damper force scale, -")
    changes = {k: v * f for k, v in law.as_dict().items() if k.endswith("_n") or k.endswith("_ns_per_m")}
    return replace(law, **changes)


def equivalent_damping(law, zdot_rms_mps: float = 0.1) -> float:
    """Statistically linearised rate of a law, N s/m: E[F Zdot] / E[Zdot^2] for Gaussian Zdot.

    The damping an equal-power linear damper would have at that RMS relative velocity. At 0.1 m/s:
    1,575 N s/m for the conventional damper (2.2.1), 1,689 for (2.4.24), 1,461 for (2.4.25).
    """
    s = check_positive("zdot_rms_mps", zdot_rms_mps, "RMS relative velocity, m/s")
    z = np.linspace(-6 * s, 6 * s, 4001)
    w = np.exp(-0.5 * (z / s) ** 2)
    return float(np.sum(law.force(z) * z * w) / np.sum(z * z * w))


# ------------------------------------------------------------ simulation


def _body_channel_names(kind: str):
    names = {"z": ("bounce_m", "bounce_rate_mps", "bounce_acc_mps2"),
             "theta": ("pitch_rad", "pitch_rate_radps", "pitch_acc_radps2"),
             "phi": ("roll_rad", "roll_rate_radps", "roll_acc_radps2")}
    return [n for c in BODY_COORDS[kind] for n in names[c]]


def channel_names(model: VehicleModel) -> list[str]:
    """Recorded channels of a vehicle run, in kernel order: the body's, then every wheel's with its suffix."""
    wheel = [name for name, _ in CHANNELS[3:]]
    return _body_channel_names(model.kind) + [f"{c}_{w}" for w in model.wheels for c in wheel]


def _as_pair(model: VehicleModel, road, coherence: str, right_phase_rad: float):
    if isinstance(road, TrackPair):
        return road
    check_coherence(coherence)
    if isinstance(road, SineRoad):
        return TrackPair.sine(road, right_phase_rad)
    if isinstance(road, RandomRoad):
        if model.kind == "half":
            return TrackPair(road, road, "identical", label=road.label)
        return TrackPair.random(road, model.track_m, coherence)
    if isinstance(road, MeasuredRoad):
        return TrackPair(road, road, "identical", label=road.name)
    raise ParameterError(f"road = {road!r}: must be a SineRoad, a RandomRoad, a MeasuredRoad or a TrackPair")


def prepare(model: VehicleModel, road, damper=None, speed_kmh: float | None = None, duration_s: float | None = None,
            *, generator=None, circuit=None, coherence: str = "isotropic", right_phase_rad: float = 0.0,
            dt_s=None, record_from_s: float = 0.0, stride: int = 1, record_dt_s=None, name: str = "",
            max_input_hz: float = S.MAX_INPUT_HZ, max_memory_mb: float = S.MAX_MEMORY_MB, dt_max_s: float = S.DT_MAX_S):
    """Build one vehicle case (validated, size checked) without running it.

    Called as :func:`regen_suspension.simulation.prepare_case` with ``vehicle=model``, which
    documents the arguments; here also ``coherence`` (:data:`~regen_suspension.tracks.COHERENCE_MODELS`,
    the left/right tracks of a random road), ``right_phase_rad`` (a sine's right track) and one
    damper per wheel (a list in :attr:`VehicleModel.wheels` order). ``road``: a sine (both tracks,
    the rear delayed), a random road (left and right tracks with ``coherence``; the half car drives
    the left one), a measured profile (both tracks) or a :class:`~regen_suspension.tracks.TrackPair`
    (e.g. :func:`~regen_suspension.tracks.read_track_pair_csv`). ``duration_s`` defaults to 20 s on a
    sine, and to the road length less the wheelbase, over the speed, otherwise.

    The guards of every model (:func:`~regen_suspension.simulation.prepare_case`): an input frequency
    above ``max_input_hz`` (Hz) and a case whose estimated memory exceeds ``max_memory_mb`` (MB) are
    refused before anything large is allocated; the step is at most ``dt_max_s``.
    """
    if not isinstance(model, VehicleModel):
        raise ParameterError(f"model = {model!r}: must be a VehicleModel (see vehicle_preset())")
    S.refuse_strings(speed_kmh=speed_kmh, duration_s=duration_s, dt_s=dt_s)
    if speed_kmh is None:
        raise ParameterError("speed_kmh = None: a vehicle needs a speed in km/h (> 0): it sets the rear axle's delay")
    v = check_positive("speed_kmh", speed_kmh, "vehicle speed, km/h") / 3.6
    pair = _as_pair(model, road, coherence, right_phase_rad)
    nw = len(model.wheels)
    dampers = list(damper) if isinstance(damper, (list, tuple)) else [damper or regenerative()] * nw
    if len(dampers) != nw:
        raise ParameterError(f"damper: {len(dampers)} given for {nw} wheels {model.wheels}: give one, or one per wheel")
    dampers = [as_damper(d) for d in dampers]
    generator = generator or thesis_generator()
    circuit = as_circuit(circuit)
    sine = isinstance(pair.left, SineRoad)
    if duration_s is None:
        duration_s = 20.0 if sine else pair.left.length_m / v - model.wheelbase_m / v
    duration_s = check_positive("duration_s", duration_s, "simulated time, s")
    label = name or f"{model.name} ({model.kind}) on {pair.name} at {speed_kmh:g} km/h"
    f_in = pair.left.max_input_frequency_hz(v)
    S.check_input_frequency(f_in, label, max_input_hz, measured=isinstance(pair.left, MeasuredRoad))
    slope = max(S.damper_max_slope(d, generator, circuit) for d in dampers)
    lam = fastest_rate(model, slope, max(S.electrical_rate(d, generator, circuit) for d in dampers))
    dt = S.step_for_rate(lam, f_in, dt_s, check_positive("dt_max_s", dt_max_s, "largest time step, s"), case=label)
    if not sine:
        dt = pair.left.adjust_dt(v, dt) if hasattr(pair.left, "adjust_dt") else dt
    n_steps = S.step_count(duration_s, dt)
    delays_s = wheel_delays_s(model, v)
    xy = model.positions()
    sides = np.sign(xy[:, 1]) if model.kind == "full" else np.zeros(nw)
    geo4 = np.zeros((nw, 4))
    geo4[:, :3] = model.geometry()
    if sine:
        om = 2 * math.pi * pair.left.frequency_hz
        geo4[:, 3] = delays_s + np.where(sides < 0, pair.right_phase_rad / om, 0.0)
        roads = tuple(pair.left for _ in range(nw))
    else:
        roads = tuple(wheel_roads(pair, sides, delays_s * v))
    corners = model.corners()
    wheel_p = np.stack([pack_params(c, d, generator, circuit) for c, d in zip(corners, dampers)])
    rec_start, stride, n_rec = S.recording(dt, n_steps, record_from_s, stride, record_dt_s)
    # before any road is sampled or a buffer allocated: the records are wider, one input per wheel
    need = nw * S.estimated_memory_mb(n_steps, n_rec, pair.left, v, dt) + n_rec * 8 * (3 * model.n_body + 11 * nw) / 1e6
    S.check_size(label, n_steps, dt, n_rec, need, max_memory_mb)
    nb = model.n_body
    y0 = np.zeros(2 * nb + 3 * nw)
    inv_m = np.zeros(3)
    inv_m[: model.n_body] = 1.0 / model.inertias()
    case = Case(p=wheel_p[0], dt_s=dt, n_steps=n_steps, road=pair.left, speed_mps=v, y0=y0, rec_start=rec_start,
                stride=stride, info={}, wheel_params=wheel_p, geometry=geo4, inv_mass=inv_m, n_body=model.n_body,
                roads=roads, model=model, state_layout=state_layout(model), run_type=VehicleRun, copy_result=False)
    if not sine:  # start resting on the road, moving with it (least squares for the body)
        first = [r.sample(v, dt, n_steps) for r in roads]  # cached: the run samples the same arrays
        x0, v0 = np.array([x[0] for x, _ in first]), np.array([w[0] for _, w in first])
        g = model.geometry()[:, :nb]
        q, *_ = np.linalg.lstsq(g, x0, rcond=None)
        qd, *_ = np.linalg.lstsq(g, v0, rcond=None)
        y0[0:2 * nb:2], y0[1:2 * nb:2] = q, qd
        y0[2 * nb::3], y0[2 * nb + 1::3] = x0, v0
    info = {"case": label, "model": model.kind, "vehicle": model.name, "speed_kmh": speed_kmh,
            "duration_s": n_steps * dt, "dt_s": dt, **pair.describe(),
            **{f"wheel_{w}_{k}": val for w, d in zip(model.wheels, dampers) for k, val in d.describe().items()
               if k in ("damper", "policy")},
            "damper": dampers[0].name if len({d.name for d in dampers}) == 1 else "mixed",
            "flux_density_t": generator.flux_density_t, "_model": model, "_dampers": tuple(dampers),
            "_generator": generator, "_circuit": circuit, "_pair": pair}
    case.info = info
    return case


def vehicle_metrics(model, body: dict, corners: list, energy: bool) -> pd.Series:
    """:meth:`VehicleRun.metrics` from the body's numbers and each wheel's road metrics.

    ``body``: ``rms`` (each body coordinate's acceleration), ``seat_rms``, ``seat_wk``, ``seat_wd_x``,
    ``seat_wd_y``; ``corners``: :func:`~regen_suspension.metrics.road_metrics` of each wheel's corner.
    """
    out = {}
    for k, nm in enumerate(BODY_COORDS[model.kind]):
        key = {"z": "rms_bounce_acc_mps2", "theta": "rms_pitch_acc_radps2", "phi": "rms_roll_acc_radps2"}[nm]
        out[key] = float(body["rms"][k])
    out["seat_rms_acc_mps2"] = float(body["seat_rms"])
    out["seat_wk_rms_mps2"] = float(body["seat_wk"])
    out["seat_wd_x_rms_mps2"] = float(body["seat_wd_x"])
    out["seat_wd_y_rms_mps2"] = float(body["seat_wd_y"])
    out["seat_vtv_mps2"] = math.sqrt(out["seat_wk_rms_mps2"] ** 2 + out["seat_wd_x_rms_mps2"] ** 2
                                     + out["seat_wd_y_rms_mps2"] ** 2)
    keep = ("dlc", "liftoff_fraction", "rms_tyre_dyn_n", "mean_pod_w", "mean_pog_w", "mean_por_w", "mean_pdiode_w",
            "mean_prb_w", "mean_pob_w", "mean_pconv_w", "mean_pclamp_w", "energy_wh_per_km", "efficiency_rms", "rms_z_m")
    total_e, total_pod = 0.0, 0.0
    for w, m in zip(model.wheels, corners):
        for k in keep:
            if k in m:
                out[f"{k}_{w}"] = float(m[k])
        total_pod += float(m.get("mean_pod_w", 0.0))
        total_e += float(m.get("energy_wh_per_km", 0.0))
    nw = len(model.wheels)
    out["total_mean_pod_w"] = total_pod
    if energy:
        out["total_energy_wh_per_km"] = total_e
        out["energy_wh_per_km_per_damper"] = total_e / nw
        out["energy_wh_per_km_per_tonne"] = total_e / (model.total_mass_kg / 1000.0)
    out["max_dlc"] = max(out[f"dlc_{w}"] for w in model.wheels)
    out["max_liftoff_fraction"] = max(out[f"liftoff_fraction_{w}"] for w in model.wheels)
    return pd.Series(out)


class VehicleRun(Run):
    """Result of one half- or full-car scenario (a :class:`~regen_suspension.simulation.Run`).

    ``df``: time-indexed channels (:func:`channel_names`): body bounce/pitch/roll displacement,
    rate and acceleration, and every wheel's quarter-car channels with the wheel as suffix
    (``force_n_fl``, ...). :meth:`corner` gives one wheel as a quarter-car :class:`Run` (the body
    point above it as the sprung mass), so every quarter-car metric applies per wheel.
    """

    def _load(self, records, copy: bool) -> None:
        self.model = self.case.model
        self.records = records.copy() if copy else records  # copy: the batch's buffer is reused
        self.names = channel_names(self.model)
        self._corners = {}

    @property
    def df(self):
        if self._df is None:
            self._df = pd.DataFrame(self.records, columns=self.names, index=pd.Index(self.t, name="t_s"))
        return self._df

    def window(self, t_from_s: float, t_to_s: float | None = None) -> dict:
        """The channels (:func:`channel_names`, arrays) for ``t_from_s <= t <= t_to_s``."""
        i0, i1 = self._window_index(t_from_s, t_to_s)
        return {n: self.records[i0:i1, k] for k, n in enumerate(self.names)}

    def body(self, kind: str = "acc") -> np.ndarray:
        """``(n, n_body)`` body displacements (``"disp"``), rates (``"rate"``) or accelerations (``"acc"``)."""
        off = {"disp": 0, "rate": 1, "acc": 2}[kind]
        return self.records[:, off: 3 * self.model.n_body: 3]

    def seat_acc(self) -> dict:
        """Seat accelerations, m/s^2: vertical, fore-aft (h theta'') and lateral (h phi'')."""
        acc = self.body("acc")
        out = {"vertical": acc @ self.model.seat_row()}
        out["fore_aft"] = self.model.seat_h_m * acc[:, 1]
        out["lateral"] = self.model.seat_h_m * acc[:, 2] if self.model.n_body > 2 else np.zeros(acc.shape[0])
        return out

    def corner(self, wheel: str):
        """Wheel ``wheel`` as a quarter-car :class:`~regen_suspension.simulation.Run`."""
        if wheel not in self.model.wheels:
            raise ParameterError(f"wheel = {wheel!r}: must be one of {self.model.wheels}")
        if wheel not in self._corners:
            j = self.model.wheels.index(wheel)
            nb = self.model.n_body
            g = self.model.geometry()[j, :nb]
            rec = np.empty((self.records.shape[0], 14))
            rec[:, 0] = self.body("disp") @ g
            rec[:, 1] = self.body("rate") @ g
            rec[:, 2] = self.body("acc") @ g
            c0 = 3 * nb + 11 * j
            rec[:, 3:] = self.records[:, c0:c0 + 11]
            info = dict(self.case.info)
            dmp = info["_dampers"][j]
            info.update({"case": f"{info['case']}, wheel {wheel}", "_vehicle": self.model.corners()[j],
                         "_damper": dmp, **dmp.describe(), "road": self.params.get("road", "")})
            c = Case(self.case.wheel_params[j].copy(), self.case.dt_s, self.case.n_steps, self.case.roads[j],
                     self.case.speed_mps, self.case.y0, self.case.rec_start, self.case.stride, info)
            self._corners[wheel] = Run(c, rec, copy=False)  # rec is this corner's own
        return self._corners[wheel]

    def metrics(self, settle_s: float = 2.0, energy: bool = True):
        """Vehicle metrics (units in names).

        * ``rms_bounce_acc_mps2``, ``rms_pitch_acc_radps2``, ``rms_roll_acc_radps2``;
        * seat: ``seat_rms_acc_mps2``, ``seat_wk_rms_mps2`` (ISO 2631-1 Wk, vertical),
          ``seat_wd_x_rms_mps2`` and ``seat_wd_y_rms_mps2`` (Wd, the pitch- and roll-induced
          horizontal accelerations) and ``seat_vtv_mps2``, their root sum of squares (comfort,
          k = 1);
        * per wheel (suffix ``_<wheel>``): ``dlc``, ``liftoff_fraction``, ``rms_tyre_dyn_n``,
          ``rms_z_m``, ``mean_pod_w`` and, for regenerative dampers, the power split ``mean_pog_w``,
          ``mean_por_w``, ``mean_pdiode_w``, ``mean_prb_w``, ``mean_pob_w``, ``mean_pconv_w``, ``mean_pclamp_w``, with
          ``efficiency_rms`` and ``energy_wh_per_km``;
        * totals: ``total_energy_wh_per_km`` (all wheels), ``energy_wh_per_km_per_damper``,
          ``energy_wh_per_km_per_tonne`` (of the model's total mass), ``total_mean_pod_w``.
        """
        i0 = int(np.searchsorted(self.t, self.t[0] + settle_s - 0.25 * self.case.dt_s))
        acc = self.body("acc")[i0:]
        seat = {k: v[i0:] for k, v in self.seat_acc().items()}
        dt = self.dt_s
        body = {"rms": [float(np.std(acc[:, k])) for k in range(self.model.n_body)],
                "seat_rms": float(np.std(seat["vertical"])), "seat_wk": weighted_rms(seat["vertical"], dt),
                "seat_wd_x": weighted_rms(seat["fore_aft"], dt, wd_weighting),
                "seat_wd_y": weighted_rms(seat["lateral"], dt, wd_weighting) if self.model.n_body > 2 else 0.0}
        return vehicle_metrics(self.model, body, [road_metrics(self.corner(w), settle_s, energy) for w in self.wheels],
                               energy)

    @property
    def wheels(self) -> tuple[str, ...]:
        return self.model.wheels

    def body_kinetic_j(self) -> np.ndarray:
        """Kinetic energy of the body's bounce, pitch and roll at every sample, J."""
        return 0.5 * (self.body("rate") ** 2) @ self.model.inertias()



# ---------------------------------------------------------------- presets

THESIS_CORNER_KG = 240.0  # thesis Table 2.3: Ms of the quarter car


def thesis_car(kind: str = "full", **changes) -> VehicleModel:
    """The thesis's car as a half or full car, consistent with its quarter car (Table 2.3).

    The thesis gives only the quarter car (Ms = 240 kg, Mu = 40 kg, Ks = 16 kN/m, Kt = 120 kN/m,
    Ct = 200 N s/m). Assumed here, as for a compact front-engined car:

    * four such corners: body mass 4 x 240 = 960 kg, the same Axle at every wheel;
    * wheelbase 2.6 m with the centre of mass 1.2 m behind the front axle (a 54/46 weight split):
      front corners carry 258.5 kg and rear corners 221.5 kg, 240 kg on average;
    * pitch inertia for a dynamic index I_y/(M a b) of 0.9, 1,451 kg m^2;
    * track 1.5 m and roll inertia for a roll index I_x/(M (t/2)^2) of 0.8, 432 kg m^2;
    * the seat at the driver's place: 0.3 m ahead of and 0.35 m left of the centre of mass, 0.5 m
      above it.

    The half car is one side of this car: half the body mass and half the pitch inertia on one
    front and one rear wheel.
    """
    if kind not in ("half", "full"):
        raise ParameterError(f"kind = {kind!r}: must be 'half' or 'full'")
    m, a, b, t = 4 * THESIS_CORNER_KG, 1.2, 1.4, 1.5
    iy = 0.9 * m * a * b
    ix = 0.8 * m * (t / 2) ** 2
    base = dict(kind=kind, body_mass_kg=m if kind == "full" else m / 2,
                pitch_inertia_kgm2=iy if kind == "full" else iy / 2, roll_inertia_kgm2=ix, a_m=a, b_m=b,
                track_m=t, name="thesis car")
    base.update(changes)
    return VehicleModel(**base)


#: the quarter-bus set the city bus is built around (see :func:`city_bus`): masses kg, stiffnesses N/m, dampings N s/m
QUARTER_BUS_SOURCE = {"m1_kg": 2500.0, "m2_kg": 320.0, "k1_n_per_m": 80_000.0, "k2_n_per_m": 500_000.0,
                      "b1_ns_per_m": 350.0, "b2_ns_per_m": 15_020.0}


def city_bus(kind: str = "full", **changes) -> VehicleModel:
    """A 12 m city bus on two axles, built around the widely copied quarter-bus set.

    Source of the corner: the bus suspension example of *Control Tutorials for MATLAB and
    Simulink* (University of Michigan, Carnegie Mellon University, University of Detroit Mercy;
    "Suspension: System Modeling"): a quarter bus of body mass M1 = 2,500 kg, suspension mass
    M2 = 320 kg, K1 = 80,000 N/m, K2 = 500,000 N/m, b1 = 350 N s/m and b2 = 15,020 N s/m.

    That set is **fixed** here, as the issue warns: b1 = 350 N s/m gives the body a damping ratio
    of 350 / (2 sqrt(80,000 x 2,500)) = 0.012, no bus has that; and 15,020 N s/m of tyre damping is
    seventy times a tyre's. b1 is not used (each wheel carries the workbook's dampers, scaled by
    :func:`preset_law_scale` to the car's damping ratio) and the tyre damping is 833 N s/m (the
    thesis car's Ct/Kt ratio, 200/120,000 s, times K2).

    Assumed for the whole bus: four such corners (body 10,000 kg), wheelbase 5.9 m with the centre
    of mass midway (every corner carries the source's 2,500 kg), the body a uniform box 12 m long,
    2.5 m wide and 3 m high for its inertias (pitch 127,500 kg m^2, dynamic index 1.47; roll 12,700
    kg m^2, roll index 1.15), track 2.1 m, and the driver's seat 4.5 m ahead of the centre of mass,
    0.7 m to the left and 0.6 m above it.
    """
    if kind not in ("half", "full"):
        raise ParameterError(f"kind = {kind!r}: must be 'half' or 'full'")
    src = QUARTER_BUS_SOURCE
    m, a, b, t = 4 * src["m1_kg"], 2.95, 2.95, 2.1
    iy = m * (12.0**2 + 3.0**2) / 12.0
    ix = m * (2.5**2 + 3.0**2) / 12.0
    axle = Axle(mu_kg=src["m2_kg"], ks_n_per_m=src["k1_n_per_m"], kt_n_per_m=src["k2_n_per_m"],
                ct_ns_per_m=src["k2_n_per_m"] * 200.0 / 120_000.0)
    base = dict(kind=kind, body_mass_kg=m if kind == "full" else m / 2,
                pitch_inertia_kgm2=iy if kind == "full" else iy / 2, roll_inertia_kgm2=ix, a_m=a, b_m=b,
                track_m=t, front=axle, rear=axle, seat_x_m=2.95, seat_y_m=0.7, seat_h_m=0.6, name="city bus")
    base.update(changes)
    return VehicleModel(**base)


PRESETS = {"thesis_car": thesis_car, "city_bus": city_bus}


def vehicle_preset(name: str = "thesis_car", kind: str = "full", **changes) -> VehicleModel:
    """A preset vehicle (:data:`PRESETS`) as a half or full car; ``changes`` override its fields."""
    if name not in PRESETS:
        raise ParameterError(f"preset = {name!r}: must be one of {tuple(PRESETS)}")
    known = [f.name for f in fields(VehicleModel)]
    unknown = sorted(set(changes) - set(known))
    if unknown:
        raise ParameterError(f"vehicle_preset({name!r}): unknown field(s) {unknown}; the fields are {known} "
                             "(the wheelbase is a_m + b_m)")
    return PRESETS[name](kind, **changes)


def preset_law_scale(model) -> float:
    """Force scale of the thesis's damper laws for a vehicle (or a quarter car), -: equal body damping ratio.

    A damping ratio c / (2 sqrt(Ks m)) is kept when c scales with sqrt(Ks m): the factor is
    ``sqrt(Ks m) / sqrt(Ks m)_thesis`` with the mean corner's Ks and sprung mass (exactly 1 for the
    thesis car, whose corners average the quarter car's 240 kg).
    """
    corners = (model,) if isinstance(model, VehicleParams) else model.corners()
    ks = float(np.mean([c.ks_n_per_m for c in corners]))
    ms = float(np.mean([c.ms_kg for c in corners]))
    return math.sqrt(ks * ms) / math.sqrt(16_000.0 * THESIS_CORNER_KG)


def vehicle_damper(model, name: str, policy: str = "feasible", re_ohm: float | None = None):
    """The workbook's damper ``name`` with its law scaled to the vehicle (:func:`preset_law_scale`).

    A fixed-Re damper is not scaled (its force follows from the generator, see :func:`sized_generator`).
    """
    d = damper_by_name(name, policy, re_ohm)
    s = preset_law_scale(model)
    if d.kind == 2 or abs(s - 1.0) < 1e-12:  # KIND_FIXED_RE
        return d
    return replace(d, law=scale_law(d.law, s))


def sized_generator(model, generator=None):
    """The thesis's generator scaled to the vehicle: coil (wire) length times :func:`preset_law_scale`.

    The motor constant k = B L Lm/Lc and the coil resistance Rc both grow with the wire length L, so
    the short-circuit damping k^2/Rc grows with it too: a factor s on L covers a target law s
    times the car's exactly as the thesis's generator covers the car's (k^2/Rc = 13.2 kN s/m against
    a largest target secant of 3.3 kN s/m). B and the magnet are unchanged; the EMF at a given
    velocity grows by s, so the charging threshold velocity E_ch/k falls by s. The coil mass grows
    with L as well.
    """
    g = generator or thesis_generator()
    s = preset_law_scale(model)
    if abs(s - 1.0) < 1e-12:
        return g
    return replace(g, wire_length_m=g.wire_length_m * s, coil_resistance_ohm=g.coil_resistance_ohm * s,
                   coil_mass_kg=g.coil_mass_kg * s)


def plausibility(model: VehicleModel, zdot_rms_mps: float = 0.1) -> "pd.DataFrame":
    """Modes of the preset with its scaled conventional damper linearised (:func:`equivalent_damping`).

    Columns of :func:`modes` plus ``ok``: body modes need a damping ratio of 0.2-0.4 and a frequency
    of 0.5-2.5 Hz, wheel hop 5-20 Hz. A preset failing this is not a preset.
    """
    d = vehicle_damper(model, "conventional")
    c = equivalent_damping(d.law, zdot_rms_mps)
    df = modes(model, c)
    body = df["dominant"].isin(list(BODY_COORDS[model.kind]))
    df["c_eq_ns_per_m"] = c
    df["ok"] = np.where(body, df["damping_ratio"].between(0.2, 0.4) & df["freq_hz"].between(0.5, 2.5),
                        df["freq_hz"].between(5.0, 20.0))
    return df


def preset_quarter(name: str = "thesis_car") -> VehicleParams:
    """The quarter car of a preset: the thesis's Table 2.3 for the car, the source's quarter bus for the bus.

    These are the corners the presets are built from (each full car's corners differ only by their
    static share of the body).
    """
    if name not in PRESETS:
        raise ParameterError(f"preset = {name!r}: must be one of {tuple(PRESETS)}")
    if name == "thesis_car":
        return thesis_vehicle()
    bus = city_bus()
    return bus.front.corner(float(bus.sprung_shares_kg()[0]))


SIZINGS = ("coil", "units")


def sized_circuit(model, generator=None, circuit=None, sizing: str = "coil"):
    """The generator and circuit of every wheel of ``model``, sized one of two ways, and the unit count.

    * ``"coil"``: :func:`sized_generator` (the wire length times the law scale s), one unit;
    * ``"units"``: n = ceil(s) of the thesis's generators side by side at each wheel, each with its
      own coil, rectifier branch and battery resistance, sharing the battery. They see the same EMF
      ``k Zdot``; their currents add. n such units are exactly one generator with the same k, the
      coil resistance Rc/n and the battery resistance r_b/n, and the controller's Re is the units'
      Re/n: so that is what is returned, with ``n``. The short-circuit damping is n k^2/Rc. With
      converters (one per unit) the n converters are one converter of the n-fold current.

    The two differ where it matters for the harvest: the battery takes ``E_b |i|`` and the current is
    ``F / k``. A longer coil raises k with the force, so the current (and the battery's power) stays
    the car's; n units keep k, so the current grows with the force.

    Returns ``(generator, circuit, n_units)``.
    """
    if sizing not in SIZINGS:
        raise ParameterError(f"sizing = {sizing!r}: must be one of {SIZINGS}")
    g = generator or thesis_generator()
    c = as_circuit(circuit)
    if sizing == "coil":
        return sized_generator(model, g), c, 1
    n = max(1, math.ceil(preset_law_scale(model) - 1e-9))
    if n == 1:
        return g, c, 1
    return (replace(g, coil_resistance_ohm=g.coil_resistance_ohm / n, coil_mass_kg=g.coil_mass_kg * n),
            c.for_units(n), n)


def state_layout(model: VehicleModel) -> tuple[str, ...]:
    """Names (with units) of the kernel's state of ``model``: body coordinates and rates, then per wheel xu, vu, i."""
    units = {"z": ("bounce_m", "bounce_rate_mps"), "theta": ("pitch_rad", "pitch_rate_radps"),
             "phi": ("roll_rad", "roll_rate_radps")}
    body = [n for c in BODY_COORDS[model.kind] for n in units[c]]
    return tuple(body + [f"{c}_{w}" for w in model.wheels for c in ("xu_m", "vu_mps", "i_a")])
