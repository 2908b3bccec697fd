"""Sweeps: sine frequency sweeps and speed sweeps, one DataFrame row per case.

Both run every case through the batched compiled integrator. A case that
fails keeps its row with the message in column ``error``; finished cases are
never lost. The sweep's DataFrame index is the swept parameter, and the
parameters of each case are columns of its row.
"""
from __future__ import annotations

import math

import numpy as np
import pandas as pd

from .dampers import Damper, damper as damper_by_name, regenerative
from .metrics import road_metrics, sine_metrics
from .parameters import ParameterError, check_positive
from .roads import Road, SineRoad
from .simulation import prepare_case, run_many

SETTLE_S = 12.0  # sine: transient allowance before the measuring window (body mode decays ~1/(zeta w) < 1.5 s)


WINDOW_S = 1.0  # steady-state metrics over whole periods spanning at least this long (and at least one period)


def sine_duration_s(frequency_hz: float, min_duration_s: float = 20.0, window_s: float = WINDOW_S,
                    settle_s: float = SETTLE_S) -> float:
    """Simulated time of a sine case: at least ``min_duration_s``, and settle + a window of whole periods."""
    period = 1.0 / frequency_hz
    periods = max(1, math.ceil(window_s / period))
    return max(min_duration_s, settle_s + periods * period)


def _as_damper(d) -> Damper:
    return damper_by_name(d) if isinstance(d, str) else d


def sine_sweep(freqs_hz, amplitude_m: float = 0.01, damper: Damper | str | None = None, *, vehicle=None,
               generator=None, circuit=None, dt_s=None, min_duration_s: float = 20.0, errors: str = "record") -> pd.DataFrame:
    """Steady-state sine response over frequency (thesis section 3.2).

    Parameters
    ----------
    freqs_hz : array_like
        Frequencies, Hz (> 0).
    amplitude_m : float
        Road elevation amplitude, m.
    damper : Damper or name
        Default: continuous asymmetric regenerative damper, feasible policy.

    Returns
    -------
    DataFrame indexed by ``freq_hz`` with the columns of
    :func:`regen_suspension.metrics.sine_metrics`, the case parameters and
    ``error``.
    """
    freqs = np.atleast_1d(np.asarray(freqs_hz, float))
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
    from .simulation import DT_MAX_S

    d = _as_damper(damper) if damper is not None else regenerative()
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
                settle_s: float = 2.0, record_dt_s: float = 1e-3, errors: str = "record") -> pd.DataFrame:
    """Random-road metrics over speed, for each road and damper (chapters 3 and 4).

    Every case drives the full length of its road, so every speed sees the
    same road.

    Parameters
    ----------
    speeds_kmh : array_like
        Speeds, km/h (> 0).
    roads : Road or list of Road
    dampers : Damper, name, or list of them
    record_dt_s : float
        Metrics are computed from samples at most this far apart (s); the
        integrator's own step is finer at high speed. 1 ms resolves the PSDs
        to 500 Hz, well above the 90 Hz of the thesis's figures.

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
    cases, keys, order = [], [], []
    dampers = [_as_damper(dd) for dd in dampers]
    for ir, r in enumerate(roads):
        for js, s in enumerate(speeds):  # dampers innermost: consecutive cases share the road samples
            for kd, d in enumerate(dampers):
                c = prepare_case(r, d, s, None, vehicle, generator, circuit, dt_s, record_dt_s=record_dt_s)
                cases.append(c)
                keys.append((r.name, damper_label(d), s))
                order.append((ir, kd, js))
    df = run_many(cases, lambda run: road_metrics(run, settle_s), errors)
    df.index = pd.MultiIndex.from_tuples(keys, names=["road_name", "damper_name", "speed_kmh"])
    return df.iloc[sorted(range(len(order)), key=order.__getitem__)]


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
