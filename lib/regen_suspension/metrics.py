"""Metrics of a run: steady-state sine response and random-road statistics.

Sine (thesis section 3.2.1): measured over whole periods at the end of the run,
after the transient has died out. "Transmissibility" is the steady-state
response amplitude over the input amplitude; because the asymmetric dampers
shift the mean position (jacking), the amplitude is taken as half the
peak-to-peak value. Peaks are refined by a parabola through the three samples
around the extreme, so they do not depend on where the samples fall.

Random roads (sections 3.2.3, 3.3, 4.2): RMS and Welch PSD of the sprung-mass
acceleration, PSD of the dynamic tyre force, DLC = RMS(dynamic tyre force) /
static tyre load, the fraction of time off the road, mean and RMS of every
power term, the regeneration efficiency and the energy per km, and the ISO
2631-1 Wk-weighted RMS acceleration.
"""
from __future__ import annotations

import functools
import math

import numba
import numpy as np
import pandas as pd
from scipy import fft as sfft

from . import _layout as L
from . import road_pass
from .integrator import controller_mode, mode_transitions, peak_re_map, switch_velocities

POWER_TERMS = ("pod_w", "pog_w", "por_w", "pdiode_w", "prb_w", "pob_w", "pob_rated_w", "pconv_w", "pclamp_w",
               "pog_minus_por_w")

# ------------------------------------------------------------------ helpers


def refined_extreme(x: np.ndarray, largest: bool = True) -> float:
    """Max (or min) of a sampled signal, refined by a parabola through 3 samples.

    The parabola is used only where the signal is locally smooth: the second
    difference at the extreme must agree within a factor 4 with those at its
    neighbours. At a kink or a jump (a mode switch, lift-off) the sample
    itself is returned, since a parabola there would overshoot.
    """
    x = np.asarray(x, float)
    k = int(np.argmax(x) if largest else np.argmin(x))
    if 1 < k < x.size - 2:
        a, b, c = x[k - 1], x[k], x[k + 1]
        den = a - 2 * b + c
        d_left = x[k - 2] - 2 * a + b
        d_right = b - 2 * c + x[k + 2]
        smooth = abs(den) <= 4.0 * min(abs(d_left), abs(d_right)) and den * d_left > 0 and den * d_right > 0
        if den != 0.0 and smooth:
            return float(b - 0.125 * (a - c) ** 2 / den)
    return float(x[k])


def positive_time_fraction(margin) -> float:
    """Fraction of the time a sampled signal is > 0, crossings placed by linear interpolation.

    Counting samples would make fractions converge only at first order in the
    step; interpolating the sign changes of a continuous margin makes them
    second order.
    """
    m = np.asarray(margin, float)
    a, b = m[:-1], m[1:]
    both = (a > 0) & (b > 0)
    cross = (a > 0) != (b > 0)
    share = np.where(cross, np.maximum(a, b).clip(min=0.0) / (np.abs(a) + np.abs(b) + 1e-300), 0.0)
    return float((both.sum() + share.sum()) / a.size)


def contact_margin(w: dict, vehicle) -> np.ndarray:
    """Minus the unclipped tyre force, N: > 0 while the wheel is off the road."""
    return -(vehicle.static_tyre_load_n + vehicle.kt_n_per_m * (w["xu_m"] - w["road_m"])
             + vehicle.ct_ns_per_m * (w["vu_mps"] - w["road_mps"]))


def charging_split(w: dict, run, points=None):
    """Share of each sample interval spent charging, from where Zdot crosses the switch points.

    The controller is memoryless, so the mode switches at fixed relative
    velocities (:func:`regen_suspension.integrator.mode_transitions`). Zdot is
    smooth, so each interval is cut where its linear interpolation crosses a
    switch point, and every piece takes the mode the controller gives at its
    midpoint. A shunt band that Zdot crosses within one step (0.12 m/s wide;
    about 1 ms at 9 Hz) is then still seen, which no sample-based margin can do.

    Where the force jumps at the switch Zdot kinks there, and the linear interpolation across the
    kink places the switch only to first order; intervals of located switches (``points``, from
    :func:`switch_points`) take the switch from the one-sided quadratic instead.

    Returns ``theta``: array of length n - 1 with values in [0, 1].
    """
    zd = np.asarray(w["zdot_mps"], float)
    mode = np.asarray(w["mode"])
    ch = (mode == L.MODE_CHARGING).astype(float)
    theta = 0.5 * (ch[:-1] + ch[1:])
    if not run.circuit.charging or zd.size < 2:
        return np.zeros(max(zd.size - 1, 0))
    lo, hi = float(zd.min()), float(zd.max())
    pad = 1e-3 * (hi - lo) + 1e-9
    zs = mode_transitions(lo - pad, hi + pad, run.case.p, 2001)  # 0.002 m/s pitch over 4 m/s; bisection after
    if zs.size == 0:
        return theta
    a, b = zd[:-1], zd[1:]
    lo_ab, hi_ab = np.minimum(a, b), np.maximum(a, b)
    crossed = np.zeros(a.size, bool)
    for z in zs:
        crossed |= (lo_ab < z) & (z < hi_ab)
    k = np.nonzero(crossed)[0]
    if k.size == 0:
        return theta
    # mode on each of the len(zs) + 1 stretches of the Zdot axis between switch points
    # (representatives inside the scanned range: beyond it there may be switch points not searched for)
    reps = np.concatenate([[0.5 * (lo - pad + zs[0])], 0.5 * (zs[:-1] + zs[1:]), [0.5 * (zs[-1] + hi + pad)]])
    charging_on = np.array([controller_mode(z, run.case.p) == L.MODE_CHARGING for z in reps])
    ak, bk = a[k, None], b[k, None]
    frac = (zs[None, :] - ak) / (bk - ak)
    frac = np.where((frac > 0.0) & (frac < 1.0), frac, np.nan)
    cuts = np.sort(np.concatenate([np.zeros((k.size, 1)), frac, np.ones((k.size, 1))], axis=1), axis=1)
    cuts = np.where(np.isnan(cuts), 1.0, cuts)  # unused cuts collapse onto the end: zero-length pieces
    mid = ak + 0.5 * (cuts[:, :-1] + cuts[:, 1:]) * (bk - ak)
    on = charging_on[np.searchsorted(zs, mid)]
    theta[k] = np.sum(np.where(on, np.diff(cuts, axis=1), 0.0), axis=1)
    if points is not None and points[0].size:
        kk, phi = points
        theta[kk] = np.where(mode[kk] == L.MODE_CHARGING, phi, 1.0 - phi)
    return theta


def switch_aware_mean(x, theta, charging, zero_in_shunt: bool = False, points=None) -> float:
    """Time mean of a sampled signal that jumps where the circuit mode switches.

    Intervals without a switch use the trapezoid rule. In an interval with
    one, the charging share ``theta`` takes the value at the charging end and
    the rest the value at the shunt end. A piece of the other mode between two
    samples of the same mode was not sampled: it is 0 for the terms that vanish
    in shunt (``zero_in_shunt``: battery, diode and r_b terms), otherwise the
    mean of the two ends.
    """
    x = np.ascontiguousarray(x, float)
    k, phi = (np.empty(0, np.int64), np.empty(0)) if points is None else points
    return float(_switch_aware_sum(x, np.ascontiguousarray(theta, float), np.ascontiguousarray(charging, np.bool_),
                                   bool(zero_in_shunt), False, np.asarray(k, np.int64), np.asarray(phi, float))
                 / (x.size - 1))


def switch_aware_mean_square(x, theta, charging, zero_in_shunt: bool = False, points=None) -> float:
    """:func:`switch_aware_mean` of ``x * x``, without forming the square."""
    x = np.ascontiguousarray(x, float)
    k, phi = (np.empty(0, np.int64), np.empty(0)) if points is None else points
    return float(_switch_aware_sum(x, np.ascontiguousarray(theta, float), np.ascontiguousarray(charging, np.bool_),
                                   bool(zero_in_shunt), True, np.asarray(k, np.int64), np.asarray(phi, float))
                 / (x.size - 1))


_segment = road_pass.segment  # the mean of one sample interval
_located_interval = road_pass.located_interval


@numba.njit(cache=True, nogil=True, error_model="numpy")
def _switch_aware_sum(x, theta, c, zero_in_shunt, square, k, phi):
    """Sum over the sample intervals of :func:`switch_aware_mean`'s segment values, in one pass.

    ``square``: of x * x. Located switches (``k``, ``phi``) replace their interval's value.
    """
    total = 0.0
    for i in range(x.size - 1):
        xa = x[i] * x[i] if square else x[i]
        xb = x[i + 1] * x[i + 1] if square else x[i + 1]
        total += _segment(xa, xb, c[i], c[i + 1], theta[i], zero_in_shunt)
    v = np.empty(6)
    for q in range(k.size):  # located switches: a trapezoid on each side of the switch, up to its limit
        j = k[q]
        for m in range(6):
            v[m] = x[j - 2 + m] * x[j - 2 + m] if square else x[j - 2 + m]
        located = _located_interval(v[0], v[1], v[2], v[3], v[4], v[5], phi[q])
        total += located - _segment(v[2], v[3], c[j], c[j + 1], theta[j], zero_in_shunt)
    return total


#: power terms that are exactly zero while the switch is on A-C (shunt)
ZERO_IN_SHUNT = ("pob_w", "pob_rated_w", "pdiode_w", "prb_w", "pconv_w", "pog_minus_por_w")


def peak_re_over_range(run, zd_min: float, zd_max: float, n: int = 501) -> float:
    """max Re over the relative velocities a run passes through, ohm.

    The controller is memoryless, Re = Re(Zdot), and Re jumps where the mode
    switches, so the sampled maximum converges only at first order; the map
    over [zd_min, zd_max] (a grid, then a finer grid around its best point:
    resolution ~1e-6 of the range) gives the peak to that resolution.
    """
    return float(peak_re_map(float(zd_min), float(zd_max), run.case.p, int(n)))


def switch_points(w: dict, run):
    """Located mode switches between samples: ``(k, phi)``, the switch at sample k + phi (0 < phi < 1).

    Only intervals whose two samples differ in mode and that have three samples of their own mode
    on each side. Zdot is continuous but kinks at a switch where the force jumps, so the crossing of
    the switch velocity is found on Zdot extrapolated from the interval's left side by a quadratic
    through its last three samples.
    """
    mode = np.asarray(w["mode"])
    n = mode.size
    if n < 7 or not run.damper.is_electrical:
        return np.empty(0, int), np.empty(0)
    k = np.nonzero(mode[:-1] != mode[1:])[0]
    k = k[(k >= 2) & (k + 3 < n)]
    k = k[(mode[k - 2] == mode[k]) & (mode[k - 1] == mode[k]) & (mode[k + 2] == mode[k + 1]) & (mode[k + 3] == mode[k + 1])]
    if k.size == 0:
        return k, np.empty(0)
    zd = np.asarray(w["zdot_mps"], float)
    p = run.case.p
    zs = switch_velocities(np.ascontiguousarray(zd[k]), np.ascontiguousarray(zd[k + 1]), p)
    # quadratic through (-2, z[k-2]), (-1, z[k-1]), (0, z[k]): z(s) = c0 + c1 s + c2 s^2
    c0 = zd[k]
    c1 = 0.5 * (3.0 * zd[k] - 4.0 * zd[k - 1] + zd[k - 2])
    c2 = 0.5 * (zd[k] - 2.0 * zd[k - 1] + zd[k - 2])
    with np.errstate(divide="ignore", invalid="ignore"):
        phi = np.clip((zs - zd[k]) / (zd[k + 1] - zd[k]), 0.0, 1.0)  # linear first guess
        for _ in range(2):  # Newton on the quadratic
            phi = np.clip(phi - (c0 + c1 * phi + c2 * phi * phi - zs) / (c1 + 2.0 * c2 * phi), 0.0, 1.0)
    phi = np.where(np.isfinite(phi), phi, 0.5)
    return k, phi


def _one_sided(x, k, phi):
    """Quadratic extrapolations of x to the switch at k + phi: (limit from the left, from the right)."""
    x = np.asarray(x, float)
    s = phi  # left: points -2, -1, 0 (samples k-2..k), evaluated at s
    left = x[k] * (s + 1.0) * (s + 2.0) / 2.0 - x[k - 1] * s * (s + 2.0) + x[k - 2] * s * (s + 1.0) / 2.0
    r = phi - 1.0  # right: points 0, 1, 2 (samples k+1..k+3), evaluated at r <= 0
    right = (x[k + 1] * (r - 1.0) * (r - 2.0) / 2.0 - x[k + 2] * r * (r - 2.0) + x[k + 3] * r * (r - 1.0) / 2.0)
    return left, right


def switch_limits(x, w: dict, run, points=None) -> np.ndarray:
    """One-sided limits of a sampled signal at each located mode switch, as extra extreme candidates.

    Where the force jumps at a switch (voltage-switched and as-printed policies, fixed Re) a signal's
    extreme sits on the jump, between two samples; the sampled maximum then converges at first order
    only. Each side's signal is extrapolated to the switch (:func:`switch_points`) from its own three
    samples. Empty when nothing switches.
    """
    k, phi = switch_points(w, run) if points is None else points
    if k.size == 0:
        return np.empty(0)
    left, right = _one_sided(x, k, phi)
    return np.concatenate([left, right])


def half_peak_to_peak(x, extra=None) -> float:
    """(max - min)/2 with refined extremes; ``extra``: further candidates (:func:`switch_limits`)."""
    return 0.5 * (_extreme(x, True, extra) - _extreme(x, False, extra))


def peak_abs(x, extra=None) -> float:
    """max |x| with refined extremes; ``extra``: further candidates (:func:`switch_limits`)."""
    return max(_extreme(x, True, extra), -_extreme(x, False, extra))


def _extreme(x, largest, extra):
    e = refined_extreme(x, largest)
    if extra is None or len(extra) == 0:
        return e
    return max(e, float(np.max(extra))) if largest else min(e, float(np.min(extra)))


def steady_window(run, periods: int | None = None, min_window_s: float = 1.0) -> dict:
    """Channels (arrays) over whole periods at the end of a sine run.

    The window is the last ``periods`` periods (default: enough whole periods
    to span ``min_window_s``, at least 1).
    """
    f = run.params["frequency_hz"]
    period = 1.0 / f
    if periods is None:
        periods = max(1, int(math.ceil(min_window_s / period)))
    t_end = run.t[-1]
    t0 = t_end - periods * period
    if t0 < run.t[0] - 1e-9:
        raise ValueError(f"run too short for {periods} whole periods of {period:g} s")
    return run.window(t0)


# ------------------------------------------------------------------- sine


def sine_metrics(run, periods: int | None = None) -> pd.Series:
    """Steady-state sine metrics of a run (section 3.2).

    Columns (units in the names): ``acc_trans`` (peak-to-peak/2 of xs'' over
    (2 pi f)^2 A), ``disp_trans`` (xs over A), ``rel_trans`` (Z over A),
    ``peak_acc_mps2``, ``peak_force_n``, ``rattle_m`` (max |Z|),
    ``peak_zdot_mps``, ``liftoff_fraction``, ``mean_pod_w``; for the
    generator dampers also ``peak_re_ohm``, ``peak_ein_v``, ``mean_pog_w``,
    ``mean_pob_w``, ``charging_fraction`` and (controller) ``tracking_rms_n``.
    """
    w = steady_window(run, periods)
    a = run.params["amplitude_m"]
    om = 2 * math.pi * run.params["frequency_hz"]
    theta, charging, pts = _switching(w, run)
    acc_lim = switch_limits(w["as_mps2"], w, run, pts)
    out = {
        "acc_trans": half_peak_to_peak(w["as_mps2"], acc_lim) / (om * om * a),  # = transmissibilities()[0]
        "disp_trans": half_peak_to_peak(w["xs_m"]) / a,
        "rel_trans": half_peak_to_peak(w["z_m"]) / a,
        "peak_acc_mps2": peak_abs(w["as_mps2"], acc_lim),
        "peak_force_n": peak_abs(w["force_n"], switch_limits(w["force_n"], w, run, pts)),
        "rattle_m": peak_abs(w["z_m"]),
        "peak_zdot_mps": peak_abs(w["zdot_mps"]),
        "liftoff_fraction": positive_time_fraction(contact_margin(w, run.vehicle)),
        "mean_pod_w": switch_aware_mean(w["pod_w"], theta, charging, points=pts),  # the trapezoid rule where nothing switches
    }
    if run.damper.is_electrical:
        zmin, zmax = refined_extreme(w["zdot_mps"], False), refined_extreme(w["zdot_mps"], True)
        out.update({
            "peak_re_ohm": peak_re_over_range(run, zmin, zmax),
            "peak_ein_v": peak_abs(w["ein_v"]),
            "mean_pog_w": switch_aware_mean(w["pog_w"], theta, charging, points=pts),
            "mean_pob_w": switch_aware_mean(w["pob_w"], theta, charging, zero_in_shunt=run.circuit.name == "bridge",
                                            points=pts),
            "charging_fraction": float(theta.mean()),
        })
        if run.damper.kind == L.KIND_CONTROLLED:
            err = w["force_n"] - w["target_n"]
            out["tracking_rms_n"] = float(np.sqrt(switch_aware_mean_square(err, theta, charging, points=pts)))
    return pd.Series(out)


def transmissibilities(run, periods: int | None = None, window: dict | None = None) -> tuple[float, float]:
    """(acceleration, relative-motion) transmissibility of a sine run: the first of :func:`sine_metrics`."""
    w = steady_window(run, periods) if window is None else window
    a = run.params["amplitude_m"]
    om = 2 * math.pi * run.params["frequency_hz"]
    acc = half_peak_to_peak(w["as_mps2"], switch_limits(w["as_mps2"], w, run) if run.damper.is_electrical else None)
    return acc / (om * om * a), half_peak_to_peak(w["z_m"]) / a


# ---------------------------------------------------------------- ISO 2631


def wk_weighting(freq_hz):
    """|Wk(f)| of ISO 2631-1 (vertical, seated), from the analog definition.

    Band limiting f1 = 0.4 Hz, f2 = 100 Hz (Q = 1/sqrt 2); a-v transition
    f3 = f4 = 12.5 Hz, Q4 = 0.63; upward step f5 = 2.37 Hz, Q5 = 0.91,
    f6 = 3.35 Hz, Q6 = 0.91; gain 1.
    """
    f = np.asarray(freq_hz, float)
    s = 2j * np.pi * f
    w1, w2, w3, w4, w5, w6 = (2 * np.pi * x for x in (0.4, 100.0, 12.5, 12.5, 2.37, 3.35))
    q1 = q2 = 1 / math.sqrt(2)
    q4, q5, q6 = 0.63, 0.91, 0.91
    hh = s * s / (s * s + w1 / q1 * s + w1 * w1)
    hl = w2 * w2 / (s * s + w2 / q2 * s + w2 * w2)
    ht = (1 + s / w3) / (1 + s / (q4 * w4) + (s / w4) ** 2)
    hs = (1 + s / (q5 * w5) + (s / w5) ** 2) / (1 + s / (q6 * w6) + (s / w6) ** 2) * (w5 / w6) ** 2
    return np.abs(hh * hl * ht * hs)


def wd_weighting(freq_hz):
    """|Wd(f)| of ISO 2631-1 (horizontal, seated), from the analog definition.

    Band limiting f1 = 0.4 Hz, f2 = 100 Hz (Q = 1/sqrt 2); a-v transition f3 = f4 = 2.0 Hz,
    Q4 = 0.63; no upward step; gain 1.
    """
    f = np.asarray(freq_hz, float)
    s = 2j * np.pi * f
    w1, w2, w3, w4 = (2 * np.pi * x for x in (0.4, 100.0, 2.0, 2.0))
    q1 = q2 = 1 / math.sqrt(2)
    q4 = 0.63
    hh = s * s / (s * s + w1 / q1 * s + w1 * w1)
    hl = w2 * w2 / (s * s + w2 / q2 * s + w2 * w2)
    ht = (1 + s / w3) / (1 + s / (q4 * w4) + (s / w4) ** 2)
    return np.abs(hh * hl * ht)


def weighted_rms(acc_mps2, dt_s: float, weighting=None) -> float:
    """Frequency-weighted RMS acceleration, m/s^2 (weighting applied in the frequency domain).

    The mean is removed and the record zero-padded to a fast FFT length N;
    then ``rms^2 = 2 sum_k |W(f_k)|^2 |X_k|^2 / (n N)`` over the one-sided
    spectrum (n samples), which is the mean square of the weighted signal
    (Parseval). ``weighting`` defaults to :func:`wk_weighting`.
    """
    x = np.asarray(acc_mps2, float)
    n = x.size
    x = x - x.mean()
    big = sfft.next_fast_len(n, real=True)
    spec = sfft.rfft(x, n=big)
    p = np.abs(spec) ** 2
    p[1:] *= 2.0
    if big % 2 == 0:
        p[-1] /= 2.0
    w2 = _weights_squared(big, float(dt_s)) if weighting is None else weighting(np.fft.rfftfreq(big, dt_s)) ** 2
    return float(math.sqrt(np.sum(p * w2) / (n * big)))


def _analog_sections(kind: str):
    """The analog biquads ``(B0, B1, B2, A0, A1, A2)`` (in s) whose product is Wk or Wd (as :func:`wk_weighting`)."""
    w1, w2 = 2 * np.pi * 0.4, 2 * np.pi * 100.0
    q12 = 1 / math.sqrt(2)
    w3 = w4 = 2 * np.pi * (12.5 if kind == "wk" else 2.0)
    q4 = 0.63
    out = [(1.0, 0.0, 0.0, 1.0, w1 / q12, w1 * w1),  # high-pass band limit
           (0.0, 0.0, w2 * w2, 1.0, w2 / q12, w2 * w2),  # low-pass band limit
           (0.0, w4 * w4 / w3, w4 * w4, 1.0, w4 / q4, w4 * w4)]  # a-v transition
    if kind == "wk":  # upward step: (s^2 + w5/q5 s + w5^2) / (s^2 + w6/q6 s + w6^2)
        w5, w6 = 2 * np.pi * 2.37, 2 * np.pi * 3.35
        out.append((1.0, w5 / 0.91, w5 * w5, 1.0, w6 / 0.91, w6 * w6))
    return out


@functools.lru_cache(maxsize=32)
def weighting_sections(kind: str, dt_s: float) -> np.ndarray:
    """ISO 2631-1 Wk (``"wk"``) or Wd (``"wd"``) as a recursive filter at sample interval dt_s:
    ``(road_pass.N_SECTIONS, 5)`` rows ``b0, b1, b2, a1, a2`` (an identity row pads Wd).

    Each analog biquad of :func:`wk_weighting` / :func:`wd_weighting` by the bilinear transform,
    pre-warped at its own pole frequency, so each section's gain is exact there and at 0 Hz; the
    warping elsewhere is below 0.1 % up to 20 Hz at 1 kHz (0.25 % at 30 Hz) (``tests/test_streamed.py``).
    """
    if kind not in ("wk", "wd"):
        raise ValueError(f"kind = {kind!r}: must be 'wk' or 'wd'")
    out = np.zeros((road_pass.N_SECTIONS, 5))
    out[:, 0] = 1.0
    for k, (b0, b1, b2, a0, a1, a2) in enumerate(_analog_sections(kind)):
        w0 = math.sqrt(a2 / a0)
        kk = w0 / math.tan(w0 * dt_s / 2.0)  # s = kk (1 - 1/z) / (1 + 1/z), exact at w0
        den = a0 * kk * kk + a1 * kk + a2
        out[k] = [(b0 * kk * kk + b1 * kk + b2) / den, 2.0 * (b2 - b0 * kk * kk) / den,
                  (b0 * kk * kk - b1 * kk + b2) / den, 2.0 * (a2 - a0 * kk * kk) / den,
                  (a0 * kk * kk - a1 * kk + a2) / den]
    return out


def weighted_rms_recursive(x, dt_s: float, kind: str = "wk", skip: int = 0) -> float:
    """Frequency-weighted RMS through the recursive filter (:func:`weighting_sections`), m/s^2.

    The filter runs from the first sample; the mean square is taken from sample ``skip`` on (the
    samples before let the filter settle). What a run reduced while it integrates reports
    (:mod:`regen_suspension.streamed`); :func:`weighted_rms` weights the recorded window's spectrum.
    """
    x = np.ascontiguousarray(x, float)
    if not 0 <= int(skip) < x.size:
        raise ValueError(f"skip = {skip}: must be in [0, {x.size - 1}], a sample of the {x.size} given")
    return float(math.sqrt(road_pass.filtered_mean_square(x, weighting_sections(kind, float(dt_s)), int(skip))))


@functools.lru_cache(maxsize=32)
def _weights_squared(n: int, dt_s: float):
    return wk_weighting(np.fft.rfftfreq(n, dt_s)) ** 2


# --------------------------------------------------------------- random roads


def welch_psd(x, dt_s: float, resolution_hz: float = 0.1):
    """One-sided Welch PSD (Hann, 50 % overlap) with about ``resolution_hz`` bins.

    Returns ``(freq_hz, psd)``; the PSD is in (unit of x)^2 / Hz.
    """
    x = np.asarray(x, float)
    nper = int(2 ** math.ceil(math.log2(1.0 / (resolution_hz * dt_s))))
    nper = min(nper, x.size)
    from scipy import signal  # imported here: scipy.signal alone doubles the package's import time

    return signal.welch(x, fs=1.0 / dt_s, nperseg=nper, detrend="constant")


def road_metrics(run, settle_s: float = 2.0, energy: bool = True) -> pd.Series:
    """Random-road metrics of a run (sections 3.2.3, 3.3, 4.2-4.3).

    The first ``settle_s`` seconds are left out; ``energy=False`` leaves out the power terms and
    what derives from them (efficiency, energy per km, charging fraction, peak Re). Columns (units
    in names):

    * ``rms_acc_mps2``, ``wk_rms_acc_mps2`` (ISO 2631-1 Wk), ``rms_z_m``, ``rms_zdot_mps`` (the
      relative velocity, which sets the efficiency: :mod:`regen_suspension.efficiency`),
      ``max_abs_z_m``;
    * ``rms_tyre_dyn_n``, ``dlc`` (RMS dynamic tyre force / static load),
      ``liftoff_fraction``;
    * ``mean_X`` and ``rms_X`` for every power term X in
      :data:`POWER_TERMS` (W);
    * ``efficiency_mean`` = mean POB / mean POG, and ``efficiency_rms`` =
      RMS POB / RMS POG (the thesis's definition, section 4.2);
    * ``energy_wh_per_km`` = mean POB x time per km, Wh/km (POB = E_b |i|, the thesis's definition),
      and ``energy_rated_wh_per_km``, the same at the battery's rated 12 V (what it stores);
    * ``charging_fraction``, ``tracking_rel`` (RMS force error / RMS target),
      ``peak_re_ohm``.

    The estimators run over the run's records in one compiled pass (:mod:`regen_suspension.road_pass`);
    :func:`road_metrics_from_columns` is the same estimators on the channel arrays (the reference).
    """
    rec = getattr(run, "quarter_records", None)
    if rec is None:  # a run without the quarter car's record layout: the estimators on its channels
        return road_metrics_from_columns(run, settle_s, energy)
    i0 = run._window_index(run.t[0] + settle_s, None)[0]
    rec = rec[i0:]
    if rec.shape[0] < 16:
        raise ValueError(f"run of {run.t[-1]:g} s is too short for settle_s = {settle_s:g} s")
    c, zis = pass_inputs(run)
    r = road_pass.sums(np.ascontiguousarray(rec), c, zis, np.ascontiguousarray(run.case.p, float))
    return metrics_from_sums(r, weighted_rms(np.ascontiguousarray(rec[:, 2]), run.dt_s), run, energy)


def pass_inputs(run):
    """``(constants, zero_in_shunt)`` of the compiled pass (:mod:`regen_suspension.road_pass`) for a quarter-car
    run, or anything with its ``damper``, ``vehicle``, ``generator`` and ``circuit``."""
    _terms, _absent, zero_in_shunt = _power_term_rules(run)
    zis = np.zeros(road_pass.N_SIGNALS, np.bool_)
    for q, k in enumerate(POWER_TERMS):
        zis[q] = zero_in_shunt(k)
    return road_pass.constants(run.vehicle, run.generator, run.circuit, run.damper.is_electrical, _force_jumps(run)), zis


def metrics_from_sums(r, wk_rms: float, run, energy: bool = True) -> pd.Series:
    """:func:`road_metrics` from the pass's result vector ``r`` (``road_pass.R_*``) and the Wk-weighted RMS.

    ``run``: the run, or anything with its ``damper``, ``vehicle``, ``generator``, ``circuit`` and
    ``params`` (:mod:`regen_suspension.streamed` reduces a run without keeping it).
    """
    jumps = _force_jumps(run)
    terms, absent, _zero = _power_term_rules(run)
    n = r[road_pass.R_N]
    intervals = n - 1

    def mean(s):
        return r[road_pass.R_SUM + s] / intervals

    def mean_square(s):
        return r[road_pass.R_SUM2 + s] / intervals

    if jumps:
        rms_acc = math.sqrt(max(mean_square(road_pass.S_ACC) - mean(road_pass.S_ACC) ** 2, 0.0))
    else:
        rms_acc = math.sqrt(r[road_pass.R_ACC_DEV2] / n)
    w = run.vehicle.static_tyre_load_n
    rms_td = math.sqrt(r[road_pass.R_TD2] / n)
    out = {
        "rms_acc_mps2": rms_acc,
        "wk_rms_acc_mps2": float(wk_rms),
        "rms_z_m": math.sqrt(r[road_pass.R_Z_DEV2] / n),
        "rms_zdot_mps": math.sqrt(r[road_pass.R_ZD2] / n),
        "max_abs_z_m": float(r[road_pass.R_MAX_Z]),
        "rms_tyre_dyn_n": rms_td,
        "dlc": rms_td / w,
        "liftoff_fraction": float(r[road_pass.R_LIFTOFF] / intervals),
    }
    tracking = None
    if run.damper.kind == L.KIND_CONTROLLED:
        if jumps:
            tracking = math.sqrt(mean_square(road_pass.S_ERR)) / math.sqrt(mean_square(road_pass.S_TARGET))
        else:
            tracking = math.sqrt(r[road_pass.R_ERR2] / n) / math.sqrt(r[road_pass.R_TARGET2] / n)
    if energy:
        for q, k in enumerate(terms):
            if absent[k]:
                out[f"mean_{k}"] = out[f"rms_{k}"] = 0.0
                continue
            out[f"mean_{k}"] = float(mean(q))
            out[f"rms_{k}"] = math.sqrt(mean_square(q))
    return _finish(out, run, energy, lambda: r[road_pass.R_THETA] / intervals, lambda: r[road_pass.R_PEAK_RE], tracking)


def road_metrics_from_columns(run, settle_s: float = 2.0, energy: bool = True) -> pd.Series:
    """:func:`road_metrics` computed on the run's channel arrays (the reference of its compiled pass)."""
    df = run.window(run.t[0] + settle_s)
    if df["as_mps2"].size < 16:
        raise ValueError(f"run of {run.t[-1]:g} s is too short for settle_s = {settle_s:g} s")
    dt = run.dt_s
    acc = df["as_mps2"]
    tyre_dyn = df["tyre_dyn_n"]
    w = run.vehicle.static_tyre_load_n
    # where the force jumps at a mode switch, the acceleration does too: its moments are taken switch-aware
    theta, charging, pts = _switching(df, run)
    if _force_jumps(run):
        acc_mean = switch_aware_mean(acc, theta, charging, points=pts)
        rms_acc = math.sqrt(max(switch_aware_mean_square(acc, theta, charging, points=pts) - acc_mean**2, 0.0))
    else:  # the force is continuous at every switch: plain sample moments (independent of where k puts the switches)
        rms_acc = float(np.sqrt(np.mean((acc - acc.mean()) ** 2)))
    out = {
        "rms_acc_mps2": rms_acc,
        "wk_rms_acc_mps2": weighted_rms(acc, dt),
        "rms_z_m": float(np.std(df["z_m"])),
        "rms_zdot_mps": float(np.sqrt(np.mean(np.square(df["zdot_mps"])))),
        "max_abs_z_m": float(np.max(np.abs(df["z_m"]))),
        "rms_tyre_dyn_n": float(np.sqrt(np.mean(tyre_dyn**2))),
        "dlc": float(np.sqrt(np.mean(tyre_dyn**2))) / w,
        "liftoff_fraction": positive_time_fraction(contact_margin(df, run.vehicle)),
    }
    tracking = _tracking_rel(df, theta, charging, pts, run) if run.damper.kind == L.KIND_CONTROLLED else None
    if energy:
        terms, absent, zero_in_shunt = _power_term_rules(run)
        for k in terms:
            if absent[k]:
                out[f"mean_{k}"] = out[f"rms_{k}"] = 0.0
                continue
            x, z = df[k], zero_in_shunt(k)
            out[f"mean_{k}"] = switch_aware_mean(x, theta, charging, z, pts)
            out[f"rms_{k}"] = math.sqrt(switch_aware_mean_square(x, theta, charging, z, pts))
    return _finish(out, run, energy, theta.mean, lambda: np.nanmax(df["re_ohm"]), tracking)


def _power_term_rules(run):
    """``(terms, absent, zero_in_shunt)``: the power terms a run reports, ``absent[k]`` where term k is 0
    throughout (no need to integrate it), and ``zero_in_shunt(k)`` where it vanishes in shunt.

    The circuit terms jump where the mode switches; their means are taken switch-aware. The converter's
    shunt band (|E_in| < V_min, a few mm/s) is often crossed between two samples: setting its terms to 0
    there and not POR would leave the split 1e-6 short of POG, so with the converter every term is
    treated alike. A clamp takes power in shunt too, so POG - POR does not vanish there.
    """
    terms = POWER_TERMS if run.damper.is_electrical else ("pod_w",)
    clamped = math.isfinite(getattr(run.circuit, "clamp_voltage_v", math.inf))
    bridge = run.circuit.name == "bridge"
    absent = {k: (k == "pconv_w" and bridge) or (k == "pclamp_w" and not clamped) for k in POWER_TERMS}

    def zero_in_shunt(k):
        return bridge and k in ZERO_IN_SHUNT and not (k == "pog_minus_por_w" and clamped)

    return terms, absent, zero_in_shunt


def _finish(out: dict, run, energy: bool, charging_fraction, peak_re, tracking) -> pd.Series:
    """The road metrics that follow from the means in ``out``: efficiencies, energy per km, and the rest.

    ``charging_fraction`` and ``peak_re`` are callables (taken only with ``energy``); ``tracking`` is
    the relative tracking error (None where the damper has no controller).
    """
    if energy and run.damper.is_electrical:
        speed = run.params.get("speed_kmh") or float("nan")
        out["efficiency_mean"] = out["mean_pob_w"] / out["mean_pog_w"] if out["mean_pog_w"] > 0 else float("nan")
        out["efficiency_rms"] = out["rms_pob_w"] / out["rms_pog_w"] if out["rms_pog_w"] > 0 else float("nan")
        hours_per_km = 1.0 / speed if speed == speed else float("nan")
        out["energy_wh_per_km"] = out["mean_pob_w"] * hours_per_km  # the thesis's POB = E_b |i|
        out["energy_rated_wh_per_km"] = out["mean_pob_rated_w"] * hours_per_km  # stored, at the rated 12 V
        out["charging_fraction"] = float(charging_fraction())
        out["peak_re_ohm"] = float(peak_re())
    if tracking is not None:  # a controller: an electrical damper
        out["tracking_rel"] = tracking
    return pd.Series(out)


def _force_jumps(run) -> bool:
    """True where the damper force jumps at a mode switch (voltage-switched, as-printed, fixed Re)."""
    d = run.damper
    return (d.is_electrical and run.circuit.charging and run.circuit.name == "bridge"
            and (d.kind == L.KIND_FIXED_RE or d.policy != "feasible"))


def _switching(w: dict, run):
    """``(theta, charging, points)`` of a window: charging shares, charging samples, located switches."""
    n = np.asarray(w["mode"]).size
    if not run.damper.is_electrical:
        return np.zeros(n - 1), np.zeros(n, bool), (np.empty(0, int), np.empty(0))
    # located switches only where the force jumps; elsewhere the trapezoid and the charging split are second order
    pts = switch_points(w, run) if _force_jumps(run) else (np.empty(0, int), np.empty(0))
    return charging_split(w, run, pts), np.asarray(w["mode"]) == L.MODE_CHARGING, pts


def _tracking_rel(w: dict, theta, charging, pts, run) -> float:
    """RMS of the force error over RMS of the target force (the error jumps at switches: switch-aware)."""
    err = w["force_n"] - w["target_n"]
    if not _force_jumps(run):
        return float(np.sqrt(np.mean(err * err)) / np.sqrt(np.mean(w["target_n"] ** 2)))
    return float(np.sqrt(switch_aware_mean_square(err, theta, charging, points=pts))
                 / np.sqrt(switch_aware_mean_square(w["target_n"], theta, charging, points=pts)))


def road_psds(run, settle_s: float = 2.0, resolution_hz: float = 0.1) -> pd.DataFrame:
    """Welch PSDs of sprung-mass acceleration ((m/s^2)^2/Hz) and dynamic tyre force (N^2/Hz)."""
    df = run.window(run.t[0] + settle_s)
    f, pa = welch_psd(df["as_mps2"], run.dt_s, resolution_hz)
    _, pt = welch_psd(df["tyre_dyn_n"], run.dt_s, resolution_hz)
    return pd.DataFrame({"psd_acc_m2s4_per_hz": pa, "psd_tyre_n2_per_hz": pt}, index=pd.Index(f, name="freq_hz"))


def energy_balance(run) -> dict:
    """Work done by the road against dissipation plus stored-energy change (J), for any model.

    Valid while every wheel stays on the road (``liftoff_fraction == 0``). Summed over the wheels
    (``run.corner(w)`` for ``w`` in ``run.wheels``; the quarter car is its own one corner):
    road work = integral of (Ft - W) * (-dxo/dt), the dynamic tyre force times the road's upward
    velocity; dissipation = damper (F Zdot) + tyre damper Ct (vu - vo)^2; stored = the body's
    kinetic energy (``run.body_kinetic_j()``) + each wheel's kinetic energy, suspension spring and
    tyre spring (about equilibrium). Integrals are trapezoidal on the recorded samples.
    """
    t = run.t
    stored = run.body_kinetic_j()
    road = damper = tyre_d = 0.0
    for w in run.wheels:
        corner = run.corner(w)
        col, v = corner.cols, corner.vehicle
        vo, xo = col["road_mps"], col["road_m"]
        road += np.trapezoid(-col["tyre_dyn_n"] * vo, t)
        damper += np.trapezoid(col["pod_w"], t)
        tyre_d += np.trapezoid(v.ct_ns_per_m * (col["vu_mps"] - vo) ** 2, t)
        stored = (stored + 0.5 * v.mu_kg * col["vu_mps"] ** 2 + 0.5 * v.ks_n_per_m * col["z_m"] ** 2
                  + 0.5 * v.kt_n_per_m * (col["xu_m"] - xo) ** 2)
    return {"road_work_j": float(road), "damper_j": float(damper), "tyre_damping_j": float(tyre_d),
            "stored_change_j": float(stored[-1] - stored[0])}
