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
quadratics), so the pass runs as a stream (:func:`feed`): a recorded run's records are fed as one
chunk (:func:`road_sums`), and a sweep's case is fed chunk by chunk while it integrates
(:func:`absorb`, :mod:`regen_suspension.streamed`), keeping five rows from one chunk for the next.

The reference is :func:`regen_suspension.metrics.road_metrics_from_columns`, the same estimators
on the channel arrays; the two agree to round-off on every damper, policy, circuit and model
(``tests/test_road_pass.py``). A recorded run's ISO 2631 Wk-weighted RMS is a frequency-domain sum over
the recorded acceleration (:func:`regen_suspension.metrics.weighted_rms`); a stream runs the
weighting as a recursive filter (:func:`_filter`).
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


# _nrt=False (regen_suspension._twins.NO_REFCOUNT): the functions that allocate nothing count no references (what
# that saved here, beside the physics, was within the noise of the 64-case sweep; feed, which allocates, counts them)
@numba.njit(cache=True, nogil=True, error_model="numpy", _nrt=False)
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


@numba.njit(cache=True, nogil=True, error_model="numpy", _nrt=False)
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


@numba.njit(cache=True, nogil=True, error_model="numpy", _nrt=False)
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


@numba.njit(cache=True, nogil=True, error_model="numpy", _nrt=False)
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


@numba.njit(cache=True, nogil=True, error_model="numpy", _nrt=False)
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


#: the fixed range of Zdot over which the controller's switch velocities are found before a run, m/s
#: (:func:`switch_grid`); a run whose Zdot leaves it is flagged (``T_BEYOND``) and reduced from its records
ZD_LIMIT = 5.0
ZD_POINTS = 10001  # 1 mm/s pitch over the range, then bisection to ~1e-13 m/s (as metrics.charging_split's grid)

# the state of a stream (:func:`stream_state`): the result vector (``R_*``), then these
(T_ROWS, T_NEXT, T_ACC0, T_Z0, T_SA1, T_SA2, T_SZ1, T_SZ2, T_MPREV, T_BEYOND) = range(N_RESULTS, N_RESULTS + 10)
T_S1 = T_BEYOND + 1  # the signals' sums over the rows (every row weight 1), then of their squares
T_S2 = T_S1 + N_SIGNALS
T_CORR = T_S2 + N_SIGNALS  # the intervals' corrections to the trapezoid: of each signal, then of its square
T_FIRST = T_CORR + 2 * N_SIGNALS  # the first row's signals
T_WK2 = T_FIRST + N_SIGNALS  # a stream's Wk-weighted acceleration squared, summed (:func:`absorb`)
N_STATE = T_WK2 + 1
CARRY = 5  #: rows a stream keeps from one chunk for the next: a located switch reads two before and three after


@numba.njit(cache=True, nogil=True, error_model="numpy")
def switch_grid(p, charging, lo, hi):
    """``(zs, on)``: the controller's switch velocities over [lo, hi] (m/s) and which stretch charges.

    ``on[q]``: the stretch of the Zdot axis below ``zs[q]`` (above the last for ``q = zs.size``) charges.
    A stream finds them once, before its run, over +-:data:`ZD_LIMIT`, so the intervals can be cut as
    the records arrive (the records' own range is known only at their end). The grid's pitch is at
    most that of :data:`ZD_POINTS` over the limit. No switch where nothing charges.
    """
    if not charging:
        return np.empty(0), np.zeros(1, np.bool_)
    n = max(ZD_POINTS, int(math.ceil((hi - lo) / (2.0 * ZD_LIMIT) * (ZD_POINTS - 1))) + 1)
    zs = mode_transitions(lo, hi, p, n)
    on = np.zeros(zs.size + 1, np.bool_)
    for q in range(zs.size + 1):
        a = lo if q == 0 else zs[q - 1]
        b = hi if q == zs.size else zs[q]
        on[q] = _controller_jit(0.5 * (a + b), p)[0] == L.MODE_CHARGING
    return zs, on


@numba.njit(cache=True, nogil=True, error_model="numpy")
def stream_state():
    """A new stream's state: nothing seen yet."""
    st = np.zeros(N_STATE)
    st[R_PEAK_RE] = -math.inf
    return st


@numba.njit(cache=True, nogil=True, error_model="numpy")
def feed(buf, lo, nrows, g0, final, st, c, zero_in_shunt, p, zs, on):
    """Feed rows ``buf[lo:nrows]`` (14 channels, global row numbers ``g0 + index``) into stream ``st``.

    ``buf[:lo]`` are the rows carried from the previous feed (at most :data:`CARRY`). Each new row
    goes into the plain sums at once; an interval is reduced when the three rows after it have come
    (a located switch's one-sided quadratics), and the last ones when ``final``. ``c``:
    :func:`constants`; ``zero_in_shunt[s]``: signal s vanishes in shunt; ``p``: the wheel's parameter
    vector; ``zs``, ``on``: :func:`switch_grid`. Call :func:`finish` after the final feed.
    """
    x = np.empty(N_SIGNALS)
    s1 = st[T_S1:T_S1 + N_SIGNALS].copy()  # locals: sums kept in st would be stored back at every row
    s2 = st[T_S2:T_S2 + N_SIGNALS].copy()
    if lo < nrows and g0 + lo == 0:  # the moments about the first sample: one pass, no cancellation
        st[T_ACC0] = buf[lo, _AS]
        st[T_Z0] = buf[lo, _XS] - buf[lo, _XU]
        st[T_MPREV] = _margin(buf[lo], c)
    acc0, z0, w = st[T_ACC0], st[T_Z0], c[C_W]
    sa1, sa2, sz1, sz2 = st[T_SA1], st[T_SA2], st[T_SZ1], st[T_SZ2]
    zd2, max_z, td2, err2, tg2, peak_re = st[R_ZD2], st[R_MAX_Z], st[R_TD2], st[R_ERR2], st[R_TARGET2], st[R_PEAK_RE]
    liftoff, m_prev, beyond = st[R_LIFTOFF], st[T_MPREV], st[T_BEYOND]
    for q in range(lo, nrows):
        row = buf[q]
        z = row[_XS] - row[_XU]
        da = row[_AS] - acc0
        sa1 += da
        sa2 += da * da
        dz = z - z0
        sz1 += dz
        sz2 += dz * dz
        zd = row[_VS] - row[_VU]
        if not abs(zd) < ZD_LIMIT:
            beyond = 1.0
        zd2 += zd * zd
        max_z = max(max_z, abs(z))
        td = row[_TY] - w
        td2 += td * td
        e = row[_F] - row[_TG]
        err2 += e * e
        tg2 += row[_TG] * row[_TG]
        if row[_RE] == row[_RE] and row[_RE] > peak_re:
            peak_re = row[_RE]
        m_cur = _margin(row, c)  # metrics.positive_time_fraction of the contact margin (the first row: m_prev = m_cur)
        if m_prev > 0.0 and m_cur > 0.0:
            if g0 + q > 0:
                liftoff += 1.0
        elif (m_prev > 0.0) != (m_cur > 0.0):
            liftoff += max(max(m_prev, m_cur), 0.0) / (abs(m_prev) + abs(m_cur) + 1e-300)
        m_prev = m_cur
        _signals_inline(row, c, x)
        for k in range(N_SIGNALS):
            s1[k] += x[k]
            s2[k] += x[k] * x[k]
        if g0 + q == 0:
            for k in range(N_SIGNALS):
                st[T_FIRST + k] = x[k]
    st[T_SA1], st[T_SA2], st[T_SZ1], st[T_SZ2] = sa1, sa2, sz1, sz2
    st[R_ZD2], st[R_MAX_Z], st[R_TD2], st[R_ERR2], st[R_TARGET2], st[R_PEAK_RE] = zd2, max_z, td2, err2, tg2, peak_re
    st[R_LIFTOFF], st[T_MPREV], st[T_BEYOND] = liftoff, m_prev, beyond
    for k in range(N_SIGNALS):  # not a slice assignment: its size check compiles an error message (about 4 s, measured)
        st[T_S1 + k] = s1[k]
        st[T_S2 + k] = s2[k]
    st[T_ROWS] = g0 + nrows
    if not (c[C_ELECTRICAL] > 0.0 and c[C_CHARGING] > 0.0):  # no interval charges: every one is a trapezoid
        return
    rec = buf[:nrows]
    last = nrows - 2 if final else nrows - 4  # the last interval (local) whose rows have all come
    k0 = int(st[T_NEXT]) - g0
    jumps = c[C_JUMPS] > 0.0
    theta = st[R_THETA]  # the running sum, not a chunk's own: the stream's sum is the same however it is chunked
    for q in range(k0, last + 1):
        ca = rec[q, _MODE] == L.MODE_CHARGING
        if ca == (rec[q + 1, _MODE] == L.MODE_CHARGING):  # the common interval: one mode, no switch crossed
            a = rec[q, _VS] - rec[q, _VU]
            b = rec[q + 1, _VS] - rec[q + 1, _VU]
            lo_ab, hi_ab = min(a, b), max(a, b)
            crossed = False
            for zq in zs:
                if lo_ab < zq < hi_ab:
                    crossed = True
                    break
            if not crossed:
                theta += 1.0 if ca else 0.0
                continue
        theta += _interval(rec, q, st, c, zero_in_shunt, p, zs, on, jumps)
    st[R_THETA] = theta
    st[T_NEXT] = g0 + max(k0, last + 1)


@numba.njit(cache=True, nogil=True, error_model="numpy")
def _interval(rec, q, st, c, zero_in_shunt, p, zs, on, jumps):
    """The charging share of interval q of ``rec`` (returned); its correction to the trapezoid (:func:`segment`)
    goes into ``st``."""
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
    if (ca and cb and th >= 1.0) or ((not ca) and (not cb) and th <= 0.0):
        return th  # the trapezoid, already summed
    xa = np.empty(N_SIGNALS)
    xb = np.empty(N_SIGNALS)
    signals(rec[q], c, xa)
    signals(rec[q + 1], c, xb)
    for s in range(N_SIGNALS):
        zis = zero_in_shunt[s]
        st[T_CORR + s] += segment(xa[s], xb[s], ca, cb, th, zis) - 0.5 * (xa[s] + xb[s])
        st[T_CORR + N_SIGNALS + s] += (segment(xa[s] * xa[s], xb[s] * xb[s], ca, cb, th, zis)
                                       - 0.5 * (xa[s] * xa[s] + xb[s] * xb[s]))
    if phi >= 0.0:  # a located switch: a trapezoid on each side of it, up to its one-sided limits
        v = np.empty((6, N_SIGNALS))
        for m in range(6):
            signals(rec[q - 2 + m], c, v[m])
        for s in range(N_SIGNALS):
            zis = zero_in_shunt[s]
            st[T_CORR + s] += (located_interval(v[0, s], v[1, s], v[2, s], v[3, s], v[4, s], v[5, s], phi)
                               - segment(v[2, s], v[3, s], ca, cb, th, zis))
            w0, w1, w2, w3, w4, w5 = (v[0, s] ** 2, v[1, s] ** 2, v[2, s] ** 2, v[3, s] ** 2, v[4, s] ** 2,
                                      v[5, s] ** 2)
            st[T_CORR + N_SIGNALS + s] += (located_interval(w0, w1, w2, w3, w4, w5, phi)
                                           - segment(w2, w3, ca, cb, th, zis))
    return th


@numba.njit(cache=True, nogil=True, error_model="numpy")
def finish(st, last_row, c):
    """The result vector (``R_*``) of a stream whose final feed has been made; ``last_row``: its last row."""
    res = st[:N_RESULTS].copy()
    n = st[T_ROWS]
    res[R_N] = n
    res[R_ACC_DEV2] = max(st[T_SA2] - st[T_SA1] * st[T_SA1] / n, 0.0)
    res[R_Z_DEV2] = max(st[T_SZ2] - st[T_SZ1] * st[T_SZ1] / n, 0.0)
    if not res[R_PEAK_RE] > -math.inf:
        res[R_PEAK_RE] = math.nan
    x = np.empty(N_SIGNALS)
    _signals_inline(last_row, c, x)
    for s in range(N_SIGNALS):  # trapezoid weights: half at the two ends
        f = st[T_FIRST + s]
        res[R_SUM + s] = st[T_S1 + s] - 0.5 * (f + x[s]) + st[T_CORR + s]
        res[R_SUM2 + s] = st[T_S2 + s] - 0.5 * (f * f + x[s] * x[s]) + st[T_CORR + N_SIGNALS + s]
    return res


def road_sums(rec, c, zero_in_shunt, p):
    """Sums of the road metrics' estimators over records ``rec`` (rows of 14 channels), see ``R_*``.

    ``c``: :func:`constants`; ``zero_in_shunt[s]``: signal s vanishes in shunt; ``p``: the wheel's
    parameter vector (for the controller's switch velocities). The stream of :func:`feed` over the
    records as one chunk: the same code as a run reduced while it integrates. (Plain Python: as a
    compiled function of its own it would link its callees again, 2.5 s more compile, measured.)

    Most intervals neither switch mode nor cross a switch velocity: their mean is the trapezoid, so
    every row goes into plain sums with trapezoid weights, and only the intervals where
    :func:`segment` differs (a switch, a crossing, a located switch) are corrected.
    """
    zd = rec[:, _VS] - rec[:, _VU]  # the records' whole range: no switch velocity beyond the grid
    lo, hi = min(-ZD_LIMIT, 1.001 * float(zd.min())), max(ZD_LIMIT, 1.001 * float(zd.max()))
    zs, on = switch_grid(p, bool(c[C_ELECTRICAL] > 0.0 and c[C_CHARGING] > 0.0), lo, hi)
    st = stream_state()
    feed(rec, 0, rec.shape[0], 0, True, st, c, zero_in_shunt, p, zs, on)
    return finish(st, rec[rec.shape[0] - 1], c)


def sums(rec, c, zero_in_shunt, p):
    """:func:`road_sums`, the first compile (or load) of its stream in this process under the keyed folder's lock."""
    compile_feed(rec, c, zero_in_shunt, p)
    return road_sums(rec, c, zero_in_shunt, p)


def compile_feed(rows, c, zero_in_shunt, p) -> None:
    """Compile (or load) a stream's functions under the keyed folder's lock, for rows like ``rows`` (no work done):
    :func:`feed`, :func:`switch_grid`, :func:`stream_state` and :func:`finish` (unlocked, one cold ``make run``
    compiled switch_grid in two processes and finish in three: 3.5 and 2.0 s of CPU in all)."""
    jit_cache.ensure_compiled(stream_state)
    jit_cache.ensure_compiled(switch_grid, p, False, -ZD_LIMIT, ZD_LIMIT)  # not charging: no switch to find
    jit_cache.ensure_compiled(finish, stream_state(), np.zeros(rows.shape[1]), c)
    jit_cache.ensure_compiled(feed, rows[:0], 0, 0, 0, False, stream_state(), c, zero_in_shunt, p, np.empty(0),
                              np.zeros(1, np.bool_))



# ------------------------------------------------------------ a run reduced while it integrates

#: filter sections per weighting (ISO 2631-1 Wk has four biquads, Wd three and an identity)
N_SECTIONS = 4  # absorb runs the wheels' Wk filter as exactly this many sections, unrolled
# a streamed case's output: per wheel the result vector, then these two; then the body's block
W_WK2 = N_RESULTS  # sum over the window of the corner's Wk-weighted acceleration squared
W_BEYOND = N_RESULTS + 1  # 1 where the corner's Zdot left the switch grid's range
W_SIZE = N_RESULTS + 2
B_N, B_SEAT1, B_SEAT2, B_WK2, B_WDX2, B_WDY2 = range(6)  # window rows; seat vertical sums; weighted sums of squares
B_ACC1 = 6  # sum of each body coordinate's acceleration about its first sample, then (B_ACC2) of its square
B_ACC2 = B_ACC1 + 3
B_ACC0 = B_ACC2 + 3  # the first samples: the seat's, then each coordinate's
B_SIZE = B_ACC0 + 4


@numba.njit(cache=True, nogil=True, error_model="numpy", inline="always")
def _section(x, b0, b1, b2, a1, a2, z0, z1):
    """One biquad (transposed direct form II) on scalars: ``(y, z0, z1)`` after sample x."""
    y = b0 * x + z0
    return y, b1 * x - a1 * y + z1, b2 * x - a2 * y


@numba.njit(cache=True, nogil=True, error_model="numpy", inline="always")
def _filter(x, coef, z):
    """One sample through a chain of biquads (transposed direct form II, :func:`_section`); ``coef[k] = b0, b1, b2,
    a1, a2``; the state ``z[k]`` is updated in place."""
    for k in range(coef.shape[0]):
        x, z[k, 0], z[k, 1] = _section(x, coef[k, 0], coef[k, 1], coef[k, 2], coef[k, 3], coef[k, 4], z[k, 0], z[k, 1])
    return x


def streams(n_cases: int, n_wheels: int, window_rows: int) -> tuple:
    """The streams of a batch of cases on ``n_wheels`` wheels in all: ``(wbuf, wst, ints, zf, body)``.

    Wheel i (over the batch's cases, in order): ``wbuf[i]`` its window of corner rows (the
    :data:`CARRY` rows carried from its last feed first, then up to ``window_rows`` new ones),
    ``wst[i]`` its stream (:func:`feed`), ``ints[i]`` = (rows in its window, rows carried, the global
    row number of its first); case c: ``body[c]`` its body's sums (``B_*``), and filter states
    ``zf[i + 3 c]`` for each of its corners' Wk, then its seat's Wk, Wd fore-aft and Wd lateral.
    """
    wst = np.zeros((n_wheels, N_STATE))
    wst[:, R_PEAK_RE] = -math.inf  # stream_state() for each
    return (np.empty((n_wheels, CARRY + window_rows, 14)), wst, np.zeros((n_wheels, 3), np.int64),
            np.zeros((n_wheels + 3 * n_cases, N_SECTIONS, 2)), np.zeros((n_cases, B_SIZE)))


def feed_window(i, final, wbuf, wst, ints, c, zero_in_shunt, p, zs, on) -> None:
    """Feed wheel i's window (:func:`streams`) to its stream (:func:`feed`) and keep the rows its next intervals need.

    Plain Python over the compiled :func:`feed`, which a recorded run's pass compiles with the same
    types: a compiled caller would link its own copy of it (a parallel reduction and its last feed
    did: 22.4 s of compile, measured).
    """
    n, lo, g0 = (int(v) for v in ints[i])
    feed(wbuf[i], lo, n, g0, final, wst[i], c, zero_in_shunt, p, zs, on)
    keep = min(CARRY, n)
    wbuf[i, :keep] = wbuf[i, n - keep:n]
    ints[i] = keep, keep, g0 + n - keep


@numba.njit(cache=True, nogil=True, error_model="numpy", _nrt=False)
def absorb(rows, rec0, skip, c, wa, wb, nb, geos, seat, filt, wbuf, wst, ints, zf, body, in_window):
    """Records ``rows`` of case c (a model's, :func:`~regen_suspension.integrator.channel_names`) into its streams.

    ``rec0``: the record number of ``rows[0]``; records before ``skip`` (the settling time) only run
    the weighting filters. Each of its wheels ``wa..wb-1`` (over the batch) gets its corner (the body
    point above it, as :meth:`~regen_suspension.vehicles.VehicleRun.corner` builds it) in its window;
    ``seat``: ``[seat row over the body coordinates (3), seat height]``; ``filt``: ``[Wk, Wd]`` sections;
    the streams as :func:`streams` lays them out.

    ``in_window``: ``rows`` are already wheel ``wa``'s window rows (a quarter car's record row is its
    corner row, so its loop can record straight into the window, every row inside the metrics'
    window): only the filter runs, and the window takes them.

    A wheel's rows go through in one loop with its Wk filter's state and its sum in locals, stored
    back after the last row (kept in ``zf`` from row to row, each sample waited on the last one's
    store: 22 ns a row, measured). Each filter and sum sees its samples in their order, so the result
    is the same to the bit.
    """
    nw = wb - wa
    f0 = wa + 3 * c
    m = rows.shape[0]
    if nb > 1:  # a half or full car's body and seat (the quarter car's body is its one corner)
        for r in range(m):
            _absorb_body(rows[r], rec0 + r >= skip, nb, nw, seat, filt, zf, f0, body[c])
    k = filt[0]
    for j in range(nw):
        i = wa + j
        z = zf[f0 + j]
        z00, z01, z10, z11, z20, z21, z30, z31 = z[0, 0], z[0, 1], z[1, 0], z[1, 1], z[2, 0], z[2, 1], z[3, 0], z[3, 1]
        wk2 = wst[i, T_WK2]
        n = ints[i, 0]
        c0 = 3 * nb + 11 * j
        for r in range(m):
            row = rows[r]
            zb = 0.0
            vb = 0.0
            ab = 0.0
            for q in range(nb):
                zb += geos[i, q] * row[3 * q]
                vb += geos[i, q] * row[3 * q + 1]
                ab += geos[i, q] * row[3 * q + 2]
            y, z00, z01 = _section(ab, k[0, 0], k[0, 1], k[0, 2], k[0, 3], k[0, 4], z00, z01)
            y, z10, z11 = _section(y, k[1, 0], k[1, 1], k[1, 2], k[1, 3], k[1, 4], z10, z11)
            y, z20, z21 = _section(y, k[2, 0], k[2, 1], k[2, 2], k[2, 3], k[2, 4], z20, z21)
            y, z30, z31 = _section(y, k[3, 0], k[3, 1], k[3, 2], k[3, 3], k[3, 4], z30, z31)
            if rec0 + r < skip:
                continue
            wk2 += y * y
            if in_window:
                continue
            w = wbuf[i, n]
            w[0], w[1], w[2] = zb, vb, ab
            for q in range(11):
                w[3 + q] = row[c0 + q]
            n += 1  # the window holds a round's records (streams): feed_window empties it after each
        z[0, 0], z[0, 1], z[1, 0], z[1, 1], z[2, 0], z[2, 1], z[3, 0], z[3, 1] = z00, z01, z10, z11, z20, z21, z30, z31
        wst[i, T_WK2] = wk2
        ints[i, 0] = n + m if in_window else n


@numba.njit(cache=True, nogil=True, error_model="numpy", inline="always")
def _absorb_body(row, inside, nb, nw, seat, filt, zf, f0, body):
    """One record of a half or full car into its body's sums (``B_*``): each coordinate's and the seat's."""
    sv = 0.0
    for k in range(nb):
        sv += seat[k] * row[3 * k + 2]
    fx = seat[3] * row[5]
    fy = seat[3] * row[8] if nb > 2 else 0.0
    wk = _filter(sv, filt[0], zf[f0 + nw])
    wdx = _filter(fx, filt[1], zf[f0 + nw + 1])
    wdy = _filter(fy, filt[1], zf[f0 + nw + 2]) if nb > 2 else 0.0
    if inside:
        if body[B_N] == 0.0:
            body[B_ACC0] = sv
            for k in range(nb):
                body[B_ACC0 + 1 + k] = row[3 * k + 2]
        body[B_N] += 1.0
        d = sv - body[B_ACC0]
        body[B_SEAT1] += d
        body[B_SEAT2] += d * d
        body[B_WK2] += wk * wk
        body[B_WDX2] += wdx * wdx
        body[B_WDY2] += wdy * wdy
        for k in range(nb):
            d = row[3 * k + 2] - body[B_ACC0 + 1 + k]
            body[B_ACC1 + k] += d
            body[B_ACC2 + k] += d * d


@numba.njit(cache=True, nogil=True, error_model="numpy")
def filtered_mean_square(x, coef, skip):
    """Mean square of x through the filter ``coef`` (:func:`_filter`), from sample ``skip`` on."""
    z = np.zeros((coef.shape[0], 2))
    acc = 0.0
    for q in range(x.size):
        y = _filter(x[q], coef, z)
        if q >= skip:
            acc += y * y
    return acc / (x.size - skip)
