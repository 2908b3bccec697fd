"""The random-road metrics of one wheel's records in one compiled pass.

:func:`regen_suspension.metrics.road_metrics` used to build every channel of a run as a NumPy array
(the derived ones too: Z, Zdot, the dynamic tyre force, the ten power terms of
:func:`regen_suspension.circuit.power_split`) and then reduce them one by one: about a third of a
road sweep's CPU time, on one thread. Here the same estimators run over the kernel's records row by
row, compiled and without the GIL, so a sweep's cases reduce on every core:

* plain moments (RMS, standard deviation, peaks, DLC) of the samples;
* the lift-off fraction from the contact margin's sign changes, placed by linear interpolation
  (:func:`regen_suspension.metrics.positive_time_fraction`);
* the charging share of every sample interval, cut where Zdot crosses the controller's switch
  velocities (:func:`regen_suspension.metrics.charging_split`), and the located switches where the
  force jumps (:func:`regen_suspension.metrics.switch_points`);
* the switch-aware means and mean squares of the power terms, the acceleration and the force
  error (:func:`regen_suspension.metrics.switch_aware_mean`).

Each interval needs the samples two before and three after it (a located switch's one-sided
quadratics), so the pass could run on a window of six rows as the kernel writes them.

The reference is :func:`regen_suspension.metrics.road_metrics_from_columns`, the same estimators
on the channel arrays; the two agree to round-off on every damper, policy, circuit and model
(``tests/test_metrics.py``). The ISO 2631 Wk-weighted RMS stays a frequency-domain sum over the
recorded acceleration (:func:`regen_suspension.metrics.weighted_rms`).
"""
from __future__ import annotations

import math

import numba
import numpy as np

from . import _layout as L
from . import jit_cache
from ._twins import JIT
from .integrator import mode_transitions, switch_velocity

_controller_jit = JIT["controller_setting"]

# columns of a quarter-car record row (simulation.CHANNELS)
_XS, _VS, _AS, _XU, _VU, _AU, _F, _TG, _TY, _I, _RE, _MODE, _XO, _VO = range(14)

# the signals whose means are taken switch-aware: the power terms in metrics.POWER_TERMS order, then three more
S_POD, S_POG, S_POR, S_PDIODE, S_PRB, S_POB, S_POB_RATED, S_PCONV, S_PCLAMP, S_POG_MINUS_POR = range(10)
S_ACC, S_ERR, S_TARGET = 10, 11, 12
N_SIGNALS = 13

# entries of the constants vector (:func:`constants`)
(C_K, C_W, C_KT, C_CT, C_RC, C_VC, C_ECH, C_RB, C_EFF, C_EB, C_ED, C_RATED, C_CONVERTER, C_ELECTRICAL, C_CHARGING,
 C_JUMPS) = range(16)
N_CONSTANTS = 16

# entries of the result vector of :func:`road_sums`: plain sums, then the switch-aware sums of each signal
R_N, R_ACC_DEV2, R_Z_DEV2, R_ZD2, R_MAX_Z, R_TD2, R_LIFTOFF, R_ERR2, R_TARGET2, R_THETA, R_PEAK_RE = range(11)
R_SUM = R_PEAK_RE + 1  # R_SUM + s: switch-aware sum of signal s over the intervals
R_SUM2 = R_SUM + N_SIGNALS  # R_SUM2 + s: of its square
N_RESULTS = R_SUM2 + N_SIGNALS


def constants(vehicle, generator, circuit, electrical: bool, jumps: bool) -> np.ndarray:
    """The constants the pass needs, from a run's parameter objects (see ``C_*``)."""
    c = np.zeros(N_CONSTANTS)
    converter = circuit.name == "converter"
    c[C_K] = generator.motor_constant
    c[C_W] = vehicle.static_tyre_load_n
    c[C_KT] = vehicle.kt_n_per_m
    c[C_CT] = vehicle.ct_ns_per_m
    c[C_RC] = generator.coil_resistance_ohm
    c[C_VC] = circuit.clamp_voltage_v
    c[C_ECH] = 0.0 if converter else circuit.threshold_v
    c[C_RB] = circuit.battery_resistance_ohm
    c[C_EFF] = getattr(circuit, "efficiency", 1.0)
    c[C_EB] = circuit.battery_voltage_v
    c[C_ED] = circuit.diode_drop_v
    c[C_RATED] = circuit.rated_voltage_v
    c[C_CONVERTER] = float(converter)
    c[C_ELECTRICAL] = float(electrical)
    c[C_CHARGING] = float(circuit.charging)
    c[C_JUMPS] = float(jumps)
    return c


@numba.njit(cache=True, nogil=True, error_model="numpy")
def segment(xa, xb, ca, cb, th, zero_in_shunt):
    """The mean of one sample interval: the trapezoid, or the charging and shunt shares of its ends.

    ``ca``, ``cb``: whether each end charges; ``th``: the interval's charging share. A piece of the
    other mode between two samples of the same mode was not sampled: it is 0 for the terms that
    vanish in shunt (``zero_in_shunt``), otherwise the mean of the two ends.
    """
    trap = 0.5 * (xa + xb)
    if (ca and cb and th >= 1.0) or ((not ca) and (not cb) and th <= 0.0):
        return trap
    x_ch = trap if (ca and cb) else (xa if ca else (xb if cb else trap))
    x_sh = trap if ((not ca) and (not cb)) else (xa if not ca else (xb if not cb else (0.0 if zero_in_shunt else trap)))
    return th * x_ch + (1.0 - th) * x_sh


@numba.njit(cache=True, nogil=True, error_model="numpy")
def located_interval(v0, v1, v2, v3, v4, v5, s):
    """Mean over a sample interval with a located switch at fraction s: a trapezoid on each side.

    ``v0..v5``: the signal at the six samples around the interval (two before its start, three after
    its end); each side's value at the switch is its own quadratic's limit.
    """
    r = s - 1.0
    left = v2 * (s + 1.0) * (s + 2.0) / 2.0 - v1 * s * (s + 2.0) + v0 * s * (s + 1.0) / 2.0
    right = v3 * (r - 1.0) * (r - 2.0) / 2.0 - v4 * r * (r - 2.0) + v5 * r * (r - 1.0) / 2.0
    return 0.5 * (v2 + left) * s + 0.5 * (right + v3) * (1.0 - s)


@numba.njit(cache=True, nogil=True, error_model="numpy", inline="always")
def _sign(x):
    return 1.0 if x > 0.0 else (-1.0 if x < 0.0 else 0.0)


def _signals(row, c, out):
    """The switch-aware signals of one record row into ``out`` (``S_*``); power terms as :func:`~regen_suspension.circuit.power_split`."""
    zd = row[_VS] - row[_VU]
    force = row[_F]
    out[S_POD] = force * zd
    out[S_ACC] = row[_AS]
    out[S_ERR] = force - row[_TG]
    out[S_TARGET] = row[_TG]
    if c[C_ELECTRICAL] == 0.0:
        for s in range(1, 10):
            out[s] = 0.0
        return
    ein = c[C_K] * zd
    i = row[_I]
    re = row[_RE]
    charging = row[_MODE] == L.MODE_CHARGING
    converter = c[C_CONVERTER] > 0.0
    rc, vc, ech, rb = c[C_RC], c[C_VC], c[C_ECH], c[C_RB]
    i2 = i * i
    pog = ein * i
    ib = i
    pclamp = 0.0
    por = i2 * (rc + re)
    if vc < math.inf:  # the clamp conducts where the external branch would need more than vc
        ib, pclamp, por = _clamp(i, re, charging, converter, rc, vc, ech, rb, por)
    ib2 = ib * ib
    if converter:
        taken = ib2 * re if charging else 0.0
        if charging:
            por = i2 * rc
        pob = c[C_EFF] * taken
        pconv = taken - pob
        pdiode = prb = 0.0
        pob_rated = pob * (c[C_RATED] / c[C_EB])
    else:
        pdiode = c[C_ED] * abs(ib) if charging else 0.0
        prb = rb * ib2 if charging else 0.0
        pob = c[C_EB] * abs(ib) if charging else 0.0
        pob_rated = c[C_RATED] * abs(ib) if charging else 0.0
        pconv = 0.0
    out[S_POG], out[S_POR], out[S_PDIODE], out[S_PRB] = pog, por, pdiode, prb
    out[S_POB], out[S_POB_RATED], out[S_PCONV], out[S_PCLAMP] = pob, pob_rated, pconv, pclamp
    out[S_POG_MINUS_POR] = pog - por


#: the signals of one row, compiled: what the corrections of the few intervals that switch call
signals = numba.njit(cache=True, nogil=True, error_model="numpy")(_signals)
#: the same inlined, for the pass over every row (a call there costs 2.5x the arithmetic; inlining it
#: everywhere lengthens the compile)
_signals_inline = numba.njit(cache=True, nogil=True, error_model="numpy", inline="always")(_signals)


@numba.njit(cache=True, nogil=True, error_model="numpy")
def _clamp(i, re, charging, converter, rc, vc, ech, rb, por):
    """``(i_branch, p_clamp, por)`` with a clamp of voltage vc across the coil (called apart: kept out of the
    common loop, which it slows 2.5-fold even when never taken)."""
    need = re * i
    if charging and not converter:
        need += rb * i + ech * _sign(i)
    if abs(need) > vc:
        r_branch = re + (rb if charging else 0.0)
        i_b = _sign(i) * ((max(vc - ech, 0.0) if (charging and not converter) else vc) / r_branch)
        ib = i_b if math.isfinite(i_b) else 0.0
        return ib, vc * abs(i - ib), i * i * rc + ib * ib * re
    return i, 0.0, por


@numba.njit(cache=True, nogil=True, error_model="numpy", inline="always")
def _margin(row, c):
    """Minus the unclipped tyre force, N (> 0 off the road): :func:`~regen_suspension.metrics.contact_margin`."""
    return -(c[C_W] + c[C_KT] * (row[_XU] - row[_XO]) + c[C_CT] * (row[_VU] - row[_VO]))


@numba.njit(cache=True, nogil=True, error_model="numpy")
def _located_phi(rec, k, p):
    """Where in interval k a located switch falls (:func:`~regen_suspension.metrics.switch_points`), or -1."""
    n = rec.shape[0]
    if k < 2 or k + 3 >= n:
        return -1.0
    m = rec[:, _MODE]
    if m[k] == m[k + 1] or m[k - 2] != m[k] or m[k - 1] != m[k] or m[k + 2] != m[k + 1] or m[k + 3] != m[k + 1]:
        return -1.0
    z0 = rec[k - 2, _VS] - rec[k - 2, _VU]
    z1 = rec[k - 1, _VS] - rec[k - 1, _VU]
    z2 = rec[k, _VS] - rec[k, _VU]
    z3 = rec[k + 1, _VS] - rec[k + 1, _VU]
    zs = switch_velocity(z2, z3, p)
    c1 = 0.5 * (3.0 * z2 - 4.0 * z1 + z0)
    c2 = 0.5 * (z2 - 2.0 * z1 + z0)
    phi = _clip01((zs - z2) / (z3 - z2))  # linear first guess, then Newton on the quadratic
    for _ in range(2):
        phi = _clip01(phi - (z2 + c1 * phi + c2 * phi * phi - zs) / (c1 + 2.0 * c2 * phi))
    return phi if math.isfinite(phi) else 0.5


@numba.njit(cache=True, nogil=True, error_model="numpy")
def _clip01(x):
    if x < 0.0:
        return 0.0
    if x > 1.0:
        return 1.0
    return x  # NaN stays NaN, as np.clip leaves it


@numba.njit(cache=True, nogil=True, error_model="numpy")
def _crossing_share(a, b, zs, on):
    """Charging share of an interval whose Zdot goes from a to b across switch velocities ``zs``.

    The interval is cut where its linear interpolation crosses each switch velocity; each piece takes
    the mode of its stretch of the Zdot axis (``on[q]``: stretch q, below ``zs[q]``, charges).
    """
    cuts = np.empty(zs.size + 2)
    nc = 1
    cuts[0] = 0.0
    for q in range(zs.size):
        f = (zs[q] - a) / (b - a)
        if 0.0 < f < 1.0:
            cuts[nc] = f
            nc += 1
    cuts[nc] = 1.0
    nc += 1
    for q in range(1, nc):  # insertion sort: a handful of cuts
        v = cuts[q]
        m = q - 1
        while m >= 0 and cuts[m] > v:
            cuts[m + 1] = cuts[m]
            m -= 1
        cuts[m + 1] = v
    th = 0.0
    for q in range(nc - 1):
        mid = a + 0.5 * (cuts[q] + cuts[q + 1]) * (b - a)
        if on[np.searchsorted(zs, mid)]:
            th += cuts[q + 1] - cuts[q]
    return th


@numba.njit(cache=True, nogil=True, error_model="numpy")
def road_sums(rec, c, zero_in_shunt, p):
    """Sums of the road metrics' estimators over records ``rec`` (rows of 14 channels), see ``R_*``.

    ``c``: :func:`constants`; ``zero_in_shunt[s]``: signal s vanishes in shunt; ``p``: the wheel's
    parameter vector (for the controller's switch velocities).

    Most intervals neither switch mode nor cross a switch velocity: their mean is the trapezoid, so
    the first pass sums every signal with trapezoid weights, and the second corrects only the
    intervals where :func:`segment` differs (a switch, a crossing, a located switch).
    """
    n = rec.shape[0]
    res = np.zeros(N_RESULTS)
    res[R_N] = n
    electrical = c[C_ELECTRICAL] > 0.0
    s_acc = s_z = 0.0
    zmin, zmax = math.inf, -math.inf
    peak_re = -math.inf
    m_prev = _margin(rec[0], c)
    x = np.empty(N_SIGNALS)
    s1 = np.zeros(N_SIGNALS)
    s2 = np.zeros(N_SIGNALS)
    for q in range(n):
        row = rec[q]
        s_acc += row[_AS]
        z = row[_XS] - row[_XU]
        s_z += z
        zd = row[_VS] - row[_VU]
        zmin = min(zmin, zd)
        zmax = max(zmax, zd)
        res[R_ZD2] += zd * zd
        res[R_MAX_Z] = max(res[R_MAX_Z], abs(z))
        td = row[_TY] - c[C_W]
        res[R_TD2] += td * td
        e = row[_F] - row[_TG]
        res[R_ERR2] += e * e
        res[R_TARGET2] += row[_TG] * row[_TG]
        if row[_RE] == row[_RE] and row[_RE] > peak_re:
            peak_re = row[_RE]
        if q > 0:  # metrics.positive_time_fraction of the contact margin
            m_cur = _margin(row, c)
            if m_prev > 0.0 and m_cur > 0.0:
                res[R_LIFTOFF] += 1.0
            elif (m_prev > 0.0) != (m_cur > 0.0):
                res[R_LIFTOFF] += max(max(m_prev, m_cur), 0.0) / (abs(m_prev) + abs(m_cur) + 1e-300)
            m_prev = m_cur
        _signals_inline(row, c, x)
        wq = 0.5 if (q == 0 or q == n - 1) else 1.0  # trapezoid weights over the intervals
        for s in range(N_SIGNALS):
            s1[s] += wq * x[s]
            s2[s] += wq * (x[s] * x[s])
    res[R_PEAK_RE] = peak_re if peak_re > -math.inf else math.nan
    mean_acc, mean_z = s_acc / n, s_z / n
    for q in range(n):
        da = rec[q, _AS] - mean_acc
        res[R_ACC_DEV2] += da * da
        dz = rec[q, _XS] - rec[q, _XU] - mean_z
        res[R_Z_DEV2] += dz * dz
    if not (electrical and c[C_CHARGING] > 0.0):  # no interval charges: every one is a trapezoid
        for s in range(N_SIGNALS):
            res[R_SUM + s] = s1[s]
            res[R_SUM2 + s] = s2[s]
        return res
    # the controller's switch velocities over the range Zdot spans (metrics.charging_split)
    pad = 1e-3 * (zmax - zmin) + 1e-9
    zs = mode_transitions(zmin - pad, zmax + pad, p, 2001)
    on = np.zeros(zs.size + 1, np.bool_)
    for q in range(zs.size + 1):
        lo = zmin - pad if q == 0 else zs[q - 1]
        hi = zmax + pad if q == zs.size else zs[q]
        on[q] = _controller_jit(0.5 * (lo + hi), p)[0] == L.MODE_CHARGING
    jumps = c[C_JUMPS] > 0.0 and n >= 7
    xa = np.empty(N_SIGNALS)
    xb = np.empty(N_SIGNALS)
    v = np.empty((6, N_SIGNALS))
    corr = np.zeros(2 * N_SIGNALS)
    theta = 0.0
    for q in range(n - 1):
        ca = rec[q, _MODE] == L.MODE_CHARGING
        cb = rec[q + 1, _MODE] == L.MODE_CHARGING
        th = 0.5 * ((1.0 if ca else 0.0) + (1.0 if cb else 0.0))
        a = rec[q, _VS] - rec[q, _VU]
        b = rec[q + 1, _VS] - rec[q + 1, _VU]
        lo_ab, hi_ab = min(a, b), max(a, b)
        for z in zs:
            if lo_ab < z < hi_ab:
                th = _crossing_share(a, b, zs, on)
                break
        phi = _located_phi(rec, q, p) if (jumps and ca != cb) else -1.0
        if phi >= 0.0:
            th = phi if ca else 1.0 - phi
        theta += th
        if (ca and cb and th >= 1.0) or ((not ca) and (not cb) and th <= 0.0):
            continue  # the trapezoid, already summed
        signals(rec[q], c, xa)
        signals(rec[q + 1], c, xb)
        for s in range(N_SIGNALS):
            zis = zero_in_shunt[s]
            corr[s] += segment(xa[s], xb[s], ca, cb, th, zis) - 0.5 * (xa[s] + xb[s])
            corr[N_SIGNALS + s] += (segment(xa[s] * xa[s], xb[s] * xb[s], ca, cb, th, zis)
                                    - 0.5 * (xa[s] * xa[s] + xb[s] * xb[s]))
        if phi >= 0.0:  # a located switch: a trapezoid on each side of it, up to its one-sided limits
            for m in range(6):
                signals(rec[q - 2 + m], c, v[m])
            for s in range(N_SIGNALS):
                zis = zero_in_shunt[s]
                corr[s] += (located_interval(v[0, s], v[1, s], v[2, s], v[3, s], v[4, s], v[5, s], phi)
                            - segment(v[2, s], v[3, s], ca, cb, th, zis))
                w0, w1, w2, w3, w4, w5 = (v[0, s] ** 2, v[1, s] ** 2, v[2, s] ** 2, v[3, s] ** 2, v[4, s] ** 2,
                                          v[5, s] ** 2)
                corr[N_SIGNALS + s] += located_interval(w0, w1, w2, w3, w4, w5, phi) - segment(w2, w3, ca, cb, th, zis)
    res[R_THETA] = theta
    for s in range(N_SIGNALS):
        res[R_SUM + s] = s1[s] + corr[s]
        res[R_SUM2 + s] = s2[s] + corr[N_SIGNALS + s]
    return res


def sums(rec, c, zero_in_shunt, p):
    """:func:`road_sums`, its first compile (or load) in this process under the keyed folder's lock."""
    jit_cache.ensure_compiled(road_sums, rec[:16], c, zero_in_shunt, p)
    return road_sums(rec, c, zero_in_shunt, p)
