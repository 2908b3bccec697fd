"""Energy-regenerative quarter-car suspension workbook.

Implements and extends the 2-DOF quarter car with a linear DC generator
damper (moving magnet, adjustable external resistance Re, rectifier and
battery charging) of the thesis *Feasibility Investigation of Energy
Regenerative Hybrid Vehicle Suspension System*.

Public API::

    import regen_suspension as rs

    run = rs.simulate(rs.city_road(), rs.regenerative("continuous_asymmetric"), speed_kmh=50)
    run.df            # time-indexed channels (CHANNEL_DOCS gives names and units)
    run.metrics()     # RMS, Wk, DLC, power split, efficiency, energy per km
    rs.sine_sweep(freqs_hz, amplitude_m=0.01, damper=rs.conventional())
    rs.speed_sweep([10, 20, 30], [rs.city_road(), rs.offroad_road()], ["conventional", "continuous_symmetric"])
    rs.grid_sweep({"speed_kmh": [40, 60], "damper": "fixed_re", "re_ohm": [0, 100]})   # any executor, resumable
    rs.make_rhs(p, xo, vo)   # plain f(t, y) for scipy.integrate.solve_ivp

    car = rs.vehicle_preset("thesis_car", "full")            # half and full cars on the same core
    rs.simulate(rs.city_road(), rs.vehicle_damper(car, "continuous_symmetric"), 50, vehicle=car).metrics()
"""
from . import jit_cache  # first: numba's cache is keyed to the source before anything is compiled
from . import paths
from .circuit import charging_threshold_mps, fixed_re_force, power_split, required_re
from .dampers import (DAMPER_NAMES, ContinuousAsymmetricLaw, ContinuousSymmetricLaw, Damper, LinearLaw,
                      PiecewiseLinearLaw, conventional, damper, fixed_re, linear, regenerative)
from .metrics import road_metrics, road_psds, sine_metrics, wd_weighting, weighted_rms, welch_psd, wk_weighting
from .linear_model import transmissibility as linear_frequency_response
from .model import STATE_LAYOUT, make_rhs, pack_params
from .parameters import (CIRCUITS, CircuitParams, ConverterParams, GeneratorParams, ParameterError, VehicleParams,
                         as_circuit, circuit_named, converter_circuit, generator_report, natural_frequencies_hz,
                         thesis_circuit, thesis_generator, thesis_vehicle)
from .roads import (ISO8608_GD_N0_M3, MeasuredRoad, ProfileError, RandomRoad, SineRoad, city_road, iso8608_road,
                    offroad_road, read_profile_csv)
from .simulation import CHANNELS, Run, SimulationError, simulate
from . import efficiency, sweeps, tracks, vehicles
from .tracks import TrackPair, read_track_pair_csv
from .vehicles import (Axle, VehicleModel, VehicleRun, sized_generator, vehicle_damper, vehicle_preset)
from .sweeps import grid_sweep, sine_sweep, speed_sweep

#: {column: description with unit} of :attr:`Run.df`
CHANNEL_DOCS = dict(CHANNELS) | {
    "z_m": "suspension deflection xs - xu, m (compression +)",
    "zdot_mps": "relative velocity Zdot = vs - vu, m/s (compression +)",
    "tyre_dyn_n": "dynamic tyre force Ft - W, N",
    "pod_w": "damper power F Zdot, W",
    "ein_v": "induced EMF k Zdot, V",
    "pog_w": "generator power E_in i, W",
    "por_w": "heat in Rc + Re, i^2 (Rc + Re), W",
    "pdiode_w": "diode loss E_d |i|, W",
    "prb_w": "battery-resistance loss r_b i^2, W",
    "pob_w": "power into the battery E_b |i| (the thesis's POB, at the 18 V charging voltage), W",
    "pob_rated_w": "the same current at the battery's rated 12 V: the power it stores, W",
    "pconv_w": "the converter's loss (1 - efficiency) i^2 R_em while it runs (0 with the bridge), W",
    "pclamp_w": "the clamp's dissipation: its voltage times the current it carries, W",
    "pog_minus_por_w": "POG - POR (the thesis's other POB), W",
}

__all__ = [
    "simulate", "Run", "SimulationError", "sine_sweep", "speed_sweep", "grid_sweep", "sweeps", "make_rhs", "pack_params",
    "linear_frequency_response", "natural_frequencies_hz", "generator_report",
    "VehicleParams", "GeneratorParams", "CircuitParams", "ParameterError",
    "thesis_vehicle", "thesis_generator", "thesis_circuit", "ConverterParams", "converter_circuit", "circuit_named",
    "as_circuit", "CIRCUITS",
    "Damper", "conventional", "regenerative", "fixed_re", "linear", "damper", "DAMPER_NAMES",
    "PiecewiseLinearLaw", "ContinuousAsymmetricLaw", "ContinuousSymmetricLaw", "LinearLaw",
    "SineRoad", "RandomRoad", "MeasuredRoad", "city_road", "offroad_road", "iso8608_road", "read_profile_csv",
    "ProfileError", "ISO8608_GD_N0_M3",
    "sine_metrics", "road_metrics", "road_psds", "welch_psd", "weighted_rms", "wk_weighting",
    "power_split", "required_re", "charging_threshold_mps", "fixed_re_force", "CHANNEL_DOCS", "paths",
    "STATE_LAYOUT", "wd_weighting", "vehicles", "tracks", "efficiency", "VehicleModel", "VehicleRun", "Axle", "vehicle_preset",
    "vehicle_damper", "sized_generator", "TrackPair", "read_track_pair_csv",
]

import gc as _gc  # noqa: E402

# What the imports above built (numba's types and compiled-code registries, pandas, scipy: most of the objects
# this process will ever hold) lives until the process ends. Moved out of the cyclic collector's generations, it is
# no longer traversed by each later full collection nor by the one at exit: a process that imports the package,
# runs one road case and exits (a notebook kernel, a papermill case, a Dask worker) takes 0.89 of the wall time
# (farm-bench, 16 alternating pairs; 0.86 without the collection first). The collection first frees the cyclic
# garbage there is; what is alive now is no longer collected as a cycle (gc.unfreeze() undoes this).
_gc.collect()
_gc.freeze()
