"""Running the models: one scenario, batches, and the time step.

The integrator is the classical fixed-step 4th-order Runge-Kutta method,
compiled with numba and run over a batch of cases in parallel (one case per
thread). It integrates a rigid body on any number of wheels
(:func:`regen_suspension.model.evaluate_body`): the quarter car is one body
coordinate on one wheel, the half and full cars (:mod:`regen_suspension.vehicles`)
two and three coordinates on two and four wheels. The main loop runs unrolled for
each of these shapes (:mod:`regen_suspension._kernels`, generated from one template
with the generic loop's operations, so bit-identical to it); a kinked step is redone in
sub-steps inside that loop where no force can jump, and switches where one can go through one
generic located refinement. Road inputs are sampled on the half-step grid, so the RK4 stages see
the exact input. The method was chosen for its accuracy per cost on this
smooth-but-kinked system; the benchmark (``make bench``) sets it against
``solve_ivp`` DOP853 at rtol 1e-10 and reports the error.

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
import os
import warnings
from dataclasses import dataclass, field

import numba
import numpy as np
import pandas as pd
from numba import prange

from . import _layout as L
from ._twins import JIT as _JIT
from ._twins import JIT as _JIT_ALL

_evaluate_body_jit = _JIT_ALL["evaluate_body"]
_wheel_rate_jit = _JIT_ALL["wheel_rate"]

_controller_jit = _JIT["controller_setting"]
from .dampers import Damper, as_damper, regenerative
from .model import N_AUX, N_STATE, fastest_rate, pack_params
from .parameters import (CircuitParams, GeneratorParams, ParameterError, VehicleParams, check_positive,
                         thesis_circuit, thesis_generator, thesis_vehicle)
from .roads import Road, SineRoad

#: numba's threading layer, pinned so that a machine with TBB installed runs what every other runs: GNU OpenMP
#: is thread-safe (a Dask worker may call the kernel from several threads) but not fork-safe (process pools
#: must use 'spawn'; :func:`regen_suspension.sweeps.grid_sweep` refuses 'fork'). NUMBA_THREADING_LAYER overrides.
THREADING_LAYER = numba.config.THREADING_LAYER if "NUMBA_THREADING_LAYER" in os.environ else "omp"
numba.config.THREADING_LAYER = THREADING_LAYER

DT_MAX_S = 1e-3
STEPS_PER_PERIOD = 10  # input samples fall on the RK4 stages exactly; see the module docstring
STABILITY_LIMIT = 0.5  # |lambda| dt allowed (RK4 is stable to 2.78; 0.5 keeps it accurate)
DIVERGENCE_BOUND = 100.0  # |x| in m or |v| in m/s beyond which a run is called diverged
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
N_WHEEL_CH = 11  # per wheel: the quarter car's channels from xu_m on (CHANNELS[3:])
BYTES_PER_RECORD = 8 * (2 * N_CH + 12)  # the kernel's buffer, Run's copies of it and 12 derived channels


class SimulationError(RuntimeError):
    """A run diverged; the message names the case and the time."""


# ------------------------------------------------------------------ kernel


@numba.njit(cache=True, error_model="numpy")
def _ev(y, u, w, mdl, dy, aux):
    """:func:`regen_suspension.model.evaluate_body` (compiled) for model ``mdl = (P, geo, inv_m, nb)``."""
    return _evaluate_body_jit(y, u, w, mdl[0], mdl[1], mdl[2], mdl[3], dy, aux)


@numba.njit(cache=True, error_model="numpy")
def _write(row, y, d, aux, u, w, nb):
    """One record: per body coordinate [q, q', q'']; per wheel the 11 wheel channels (:func:`channel_names`)."""
    for k in range(nb):
        row[3 * k] = y[2 * k]
        row[3 * k + 1] = y[2 * k + 1]
        row[3 * k + 2] = d[2 * k + 1]
    for j in range(aux.shape[0]):
        o = 2 * nb + 3 * j
        c = 3 * nb + N_WHEEL_CH * j
        row[c] = y[o]
        row[c + 1] = y[o + 1]
        row[c + 2] = d[o + 1]
        row[c + 3] = aux[j, 0]
        row[c + 4] = aux[j, 1]
        row[c + 5] = aux[j, 5]
        row[c + 6] = aux[j, 2]
        row[c + 7] = aux[j, 3]
        row[c + 8] = aux[j, 4]
        row[c + 9] = u[j]
        row[c + 10] = w[j]


@numba.njit(cache=True, error_model="numpy")
def _record(row, y, u, w, mdl):
    """Write the channels of state y at one instant into ``row``."""
    d = np.empty(y.size)
    aux = np.empty((mdl[0].shape[0], N_AUX))
    _ev(y, u, w, mdl, d, aux)
    _write(row, y, d, aux, u, w, mdl[3])


SUBSTEPS = 4  # RK4 sub-steps across a kink (dt/4); a jump is located instead (see _located)
# rows of the per-case workspace of the refinements (no allocation inside the time loop); each
# function owns its rows, so no two live buffers share one
WS_UA = 0  # _rk4_piece: interpolated inputs (6 rows)
WS_K = 6  # _rk4_piece: stages and the stage state (5 rows)
WS_PIECE = 11  # _pieces
WS_MODES = 12  # _modes_at
WS_CROSS = 13  # _crossing
WS_LOC = 14  # _locate_in (5 rows)
WS_STEP = 19  # _located (2 rows)
WS_ROWS = 21


@numba.njit(cache=True, error_model="numpy")
def _quad(u0, u1, u2, s):
    """Quadratic through (0, u0), (1/2, u1), (1, u2), evaluated at s in [0, 1]."""
    return 2.0 * (s - 0.5) * (s - 1.0) * u0 - 4.0 * s * (s - 1.0) * u1 + 2.0 * s * (s - 0.5) * u2


@numba.njit(cache=True, error_model="numpy")
def _interp(uu, s, u, w):
    """Road input under every wheel at fraction s of the step (rows of uu: u0, w0, u1, w1, u2, w2)."""
    for j in range(u.size):
        u[j] = _quad(uu[0, j], uu[2, j], uu[4, j], s)
        w[j] = _quad(uu[1, j], uu[3, j], uu[5, j], s)


@numba.njit(cache=True, error_model="numpy")
def _rk4_piece(x, uu, sa, sc, dt, mdl, out, ws):
    """One RK4 step over [sa dt, sc dt] of the main step, road input interpolated quadratically.

    Writes the new state into ``out``; returns whether the regime changed across the stages.
    ``ws`` is the case's workspace (:func:`_workspace`).
    """
    n = x.size
    nw = uu.shape[1]
    h = (sc - sa) * dt
    sb = 0.5 * (sa + sc)
    rows, aux = ws[0], ws[1][0]
    ua, wa, ub, wb = rows[WS_UA][:nw], rows[WS_UA + 1][:nw], rows[WS_UA + 2][:nw], rows[WS_UA + 3][:nw]
    uc, wc = rows[WS_UA + 4][:nw], rows[WS_UA + 5][:nw]
    _interp(uu, sa, ua, wa)
    _interp(uu, sb, ub, wb)
    _interp(uu, sc, uc, wc)
    ka, kb, kc, ke, t = rows[WS_K][:n], rows[WS_K + 1][:n], rows[WS_K + 2][:n], rows[WS_K + 3][:n], rows[WS_K + 4][:n]
    ra = _ev(x, ua, wa, mdl, ka, aux)
    hh = 0.5 * h
    for q in range(n):
        t[q] = x[q] + hh * ka[q]
    rb = _ev(t, ub, wb, mdl, kb, aux)
    for q in range(n):
        t[q] = x[q] + hh * kb[q]
    rc = _ev(t, ub, wb, mdl, kc, aux)
    for q in range(n):
        t[q] = x[q] + h * kc[q]
    rd = _ev(t, uc, wc, mdl, ke, aux)
    h6 = h / 6.0
    for q in range(n):
        out[q] = x[q] + h6 * (ka[q] + 2.0 * kb[q] + 2.0 * kc[q] + ke[q])
    return not (ra == rb and ra == rc and ra == rd)


@numba.njit(cache=True, error_model="numpy")
def _wheel_can_jump(p):
    """True where a mode switch makes this wheel's right-hand side jump (not merely kink).

    The voltage-switched and as-printed policies and the fixed Re make the force jump at the
    threshold; with the coil inductance the force is continuous but di/dt jumps.
    """
    if p[L.KIND] == L.KIND_LAW or p[L.CHARGING] < 0.5:
        return False
    return p[L.KIND] == L.KIND_FIXED_RE or p[L.POLICY] != L.POLICY_FEASIBLE or p[L.L_E] > 0.0


@numba.njit(cache=True, error_model="numpy")
def _force_can_jump(P):
    """True where any wheel's right-hand side can jump at a mode switch."""
    for j in range(P.shape[0]):
        if _wheel_can_jump(P[j]):
            return True
    return False


@numba.njit(cache=True, error_model="numpy")
def _kinked_pieces(x, uu, sa, sc, dt, mdl, out, ws):
    """RK4 over [sa, sc] of the step; redone in SUBSTEPS pieces when its stages see a kink."""
    if _rk4_piece(x, uu, sa, sc, dt, mdl, out, ws):
        _pieces(x, uu, sa, sc, dt, mdl, out, ws)


@numba.njit(cache=True, error_model="numpy")
def _pieces(x, uu, sa, sc, dt, mdl, out, ws):
    """RK4 over [sa, sc] of the step in SUBSTEPS equal pieces (result in ``out``)."""
    cur = ws[0][WS_PIECE][: x.size]
    cur[:] = x
    for m in range(SUBSTEPS):
        qa = sa + (sc - sa) * m / SUBSTEPS
        qc = sa + (sc - sa) * (m + 1.0) / SUBSTEPS
        _rk4_piece(cur, uu, qa, qc, dt, mdl, out, ws)
        cur[:] = out


@numba.njit(cache=True, error_model="numpy")
def switch_velocity(za, zb, p):
    """Relative velocity (m/s) between za and zb at which the circuit mode switches.

    Closed form where the mode follows ``|E_in| > E_ch`` (voltage-switched and as-printed policies,
    fixed Re): ``|Zdot| = E_ch / k``. Otherwise (the feasible policy with inductance) bisection on
    the memoryless controller, to ~1e-15 m/s.
    """
    if p[L.KIND] == L.KIND_FIXED_RE or p[L.POLICY] != L.POLICY_FEASIBLE:
        z0 = (p[L.E_B] + p[L.E_D]) / p[L.K_MOTOR]
        lo, hi = min(za, zb), max(za, zb)
        if lo <= z0 <= hi and not (lo <= -z0 <= hi and abs(za + z0) < abs(za - z0)):
            return z0
        return -z0
    return _bisect_mode(za, zb, p)


@numba.njit(cache=True, error_model="numpy")
def switch_velocities(za, zb, p):
    """:func:`switch_velocity` for each pair of arrays ``za[j], zb[j]`` (compiled: one call for all)."""
    out = np.empty(za.size)
    for j in range(za.size):
        out[j] = switch_velocity(za[j], zb[j], p)
    return out


@numba.njit(cache=True, error_model="numpy")
def _bisect_mode(lo, hi, p):
    """The relative velocity between lo and hi (modes differ there) where the controller's mode switches."""
    mode_lo = _controller_jit(lo, p)[0]
    for _ in range(64):
        mid = 0.5 * (lo + hi)
        if _controller_jit(mid, p)[0] == mode_lo:
            lo = mid
        else:
            hi = mid
    return 0.5 * (lo + hi)


MAX_SWITCHES = 4  # mode switches located within one step (then the rest of the step is sub-stepped)
SWITCH_TOL = 1e-12  # location of a switch, as a fraction of the step


@numba.njit(cache=True, error_model="numpy")
def _held(P, modes):
    for j in range(P.shape[0]):
        P[j, L.FORCE_MODE] = L.FORCE_CHARGING if modes[j] == L.MODE_CHARGING else L.FORCE_SHUNT


@numba.njit(cache=True, error_model="numpy")
def _release(P):
    for j in range(P.shape[0]):
        P[j, L.FORCE_MODE] = L.FORCE_NONE


@numba.njit(cache=True, error_model="numpy")
def _modes_at(x, u, w, mdl, modes, ws):
    """Every wheel's circuit mode in state x (no mode held)."""
    _release(mdl[0])
    d = ws[0][WS_MODES][: x.size]
    aux = ws[1][1]
    _ev(x, u, w, mdl, d, aux)
    for j in range(modes.size):
        modes[j] = aux[j, 4]


@numba.njit(cache=True, error_model="numpy")
def _crossing(x, uu, s, sc, dt, mdl, j, ga, gb, zs, ws):
    """Fraction of the step in [s, sc] where wheel j's Zdot reaches zs (Illinois on the held integration)."""
    q = ws[0][WS_CROSS][: x.size]
    a, b = s, sc
    side = 0
    for _it in range(60):
        if b - a <= SWITCH_TOL:
            break
        c = (a * gb - b * ga) / (gb - ga)
        if not (a < c < b):
            c = 0.5 * (a + b)
        _kinked_pieces(x, uu, s, c, dt, mdl, q, ws)
        gc = _wheel_rate_jit(q, j, mdl[1], mdl[3]) - zs
        if gc == 0.0:
            a = b = c
            break
        if (gc > 0.0) == (ga > 0.0):
            a, ga = c, gc
            if side == -1:
                gb *= 0.5  # Illinois: halve the retained end's value
            side = -1
        else:
            b, gb = c, gc
            if side == 1:
                ga *= 0.5
            side = 1
    return b


@numba.njit(cache=True, error_model="numpy")
def _locate_in(x_in, uu, sa, sc, dt, mdl, out, ws):
    """RK4 over [sa, sc] of the step with each mode switch located and restarted from.

    Every wheel's mode at the piece's start is held (its force law continued smoothly,
    ``P[j, FORCE_MODE]``) and integrated to the piece's end; for each wheel whose mode there
    differs, the time at which its Zdot reaches the switch velocity (:func:`switch_velocity`) is
    found by the Illinois method on the held integration. The state is advanced to the earliest
    such switch, that wheel's mode changes, and the piece resumes from there. No RK4 stage then
    straddles a jump, and RK4 keeps its order. ``P`` is the kernel's own copy; its FORCE_MODE
    entries are released before returning.
    """
    P, geo, nb = mdl[0], mdl[1], mdl[3]
    nw = P.shape[0]
    rows = ws[0]
    x = rows[WS_LOC][: x_in.size]
    x[:] = x_in
    y = rows[WS_LOC + 1][: x_in.size]
    modes, end, zs = rows[WS_LOC + 2][:nw], rows[WS_LOC + 3][:nw], rows[WS_LOC + 4][:nw]
    s = sa
    _modes_at(x, uu[0], uu[1], mdl, modes, ws)
    for _k in range(MAX_SWITCHES):
        _held(P, modes)
        _kinked_pieces(x, uu, s, sc, dt, mdl, y, ws)
        _modes_at(y, uu[4], uu[5], mdl, end, ws)
        same = True
        for j in range(nw):
            if end[j] != modes[j]:
                same = False
                zs[j] = switch_velocity(_wheel_rate_jit(x, j, geo, nb), _wheel_rate_jit(y, j, geo, nb), P[j])
        if same:  # no net switch: a kink only (tyre, law branch, Re clamp)
            _kinked_pieces(x, uu, s, sc, dt, mdl, out, ws)
            return
        _held(P, modes)
        best, first = sc, -1
        for j in range(nw):
            if end[j] != modes[j]:
                za = _wheel_rate_jit(x, j, geo, nb)
                zb = _wheel_rate_jit(y, j, geo, nb)
                b = _crossing(x, uu, s, sc, dt, mdl, j, za - zs[j], zb - zs[j], zs[j], ws)
                if first < 0 or b < best:
                    best, first = b, j
        _kinked_pieces(x, uu, s, best, dt, mdl, y, ws)
        x[:] = y
        s = best
        modes[first] = end[first]
        if s >= sc:
            _release(P)
            out[:] = x
            return
    _release(P)
    _kinked_pieces(x, uu, s, sc, dt, mdl, out, ws)


@numba.njit(cache=True, error_model="numpy")
def _located(x, uu, dt, mdl, out, ws):
    """A step across which the right-hand side can jump: SUBSTEPS pieces, switches located in each.

    A piece whose stages all see one regime is kept; otherwise :func:`_locate_in` redoes it. The
    pieces catch a shunt band that Zdot crosses and leaves again within one step (the mode at the
    step's two ends is then the same), which a single located step would miss.
    """
    cur = ws[0][WS_STEP][: x.size]
    y = ws[0][WS_STEP + 1][: x.size]
    cur[:] = x
    for m in range(SUBSTEPS):
        sa = m / SUBSTEPS
        sc = (m + 1.0) / SUBSTEPS
        _release(mdl[0])
        if _rk4_piece(cur, uu, sa, sc, dt, mdl, y, ws):
            _locate_in(cur, uu, sa, sc, dt, mdl, y, ws)
        cur[:] = y
    out[:] = cur


@numba.njit(cache=True, error_model="numpy")
def _substeps(x, uu, dt, mdl, out, ws):
    """Redo a step that straddles a kink in SUBSTEPS pieces, or locate the switch where the force jumps."""
    if _force_can_jump(mdl[0]):
        _located(x, uu, dt, mdl, out, ws)
    else:
        _pieces(x, uu, 0.0, 1.0, dt, mdl, out, ws)  # the full step was seen to straddle


@numba.njit(cache=True, error_model="numpy")
def _run_one(P, geo, inv_m, nb, dt, n_steps, xo, vo, sine, shifts, y0, rec_start, stride, out, width):
    """Integrate one case (any model) with RK4; return -1, or the step at which it diverged.

    Road input: wheel j's samples ``xo[j ns:(j + 1) ns]``, ``vo[...]`` on the half-step grid
    (``ns = 2 n_steps + 1``), or, when ``sine = (amplitude, omega)`` has omega > 0, the sine
    delayed by ``shifts[j]`` seconds, generated on the fly by rotation (re-anchored every 256
    steps; error ~1e-15).

    A step whose four stages do not all see the same regime (tyre contact, damper-law branch,
    circuit mode, at any wheel) straddles a kink of the right-hand side, where RK4 loses its
    order; that step is redone as SUBSTEPS smaller steps, with every jump located. The first
    stage of each step is also the record of the state it starts from, so recording costs no
    extra evaluation. ``out`` is the case's flat record buffer, ``width`` channels per row.
    """
    mdl = (P, geo, inv_m, nb)
    nw = P.shape[0]
    n = y0.size
    ns = 2 * n_steps + 1
    y = y0.copy()
    x = np.empty(n)
    ka, kb, kc, ke, t = np.empty(n), np.empty(n), np.empty(n), np.empty(n), np.empty(n)
    aux = np.empty((nw, N_AUX))
    uu = np.empty((6, nw))  # for the refinements; the main path reads the inputs below
    ws = (np.empty((WS_ROWS, max(n, nw))), np.empty((2, nw, N_AUX)))
    u0, w0, u1, w1, u2, w2 = np.empty(nw), np.empty(nw), np.empty(nw), np.empty(nw), np.empty(nw), np.empty(nw)
    s0 = np.zeros(nw)
    c0 = np.ones(nw)
    h2 = 0.5 * dt
    h6 = dt / 6.0
    amp, om = sine[0], sine[1]
    analytic = om > 0.0
    ch, sh = math.cos(om * h2), math.sin(om * h2)
    r = 0
    for n_ in range(n_steps):
        jj = 2 * n_
        if analytic:
            for j in range(nw):
                if n_ % 256 == 0:
                    ang = om * jj * h2 - om * shifts[j]
                    s0[j], c0[j] = math.sin(ang), math.cos(ang)
                s1, c1 = s0[j] * ch + c0[j] * sh, c0[j] * ch - s0[j] * sh
                s2, c2 = s1 * ch + c1 * sh, c1 * ch - s1 * sh
                u0[j], w0[j] = -amp * s0[j], -amp * om * c0[j]
                u1[j], w1[j] = -amp * s1, -amp * om * c1
                u2[j], w2[j] = -amp * s2, -amp * om * c2
                s0[j], c0[j] = s2, c2
        else:
            for j in range(nw):
                b = j * ns + jj
                u0[j], w0[j], u1[j] = xo[b], vo[b], xo[b + 1]
                w1[j], u2[j], w2[j] = vo[b + 1], xo[b + 2], vo[b + 2]
        x, y = y, x  # x: the state at the step's start
        ra = _ev(x, u0, w0, mdl, ka, aux)
        m = n_ - rec_start
        if m >= 0 and m % stride == 0:
            _write(out[r * width:(r + 1) * width], x, ka, aux, u0, w0, nb)
            r += 1
        for q in range(n):
            t[q] = x[q] + h2 * ka[q]
        rb = _ev(t, u1, w1, mdl, kb, aux)
        for q in range(n):
            t[q] = x[q] + h2 * kb[q]
        rc = _ev(t, u1, w1, mdl, kc, aux)
        for q in range(n):
            t[q] = x[q] + dt * kc[q]
        rd = _ev(t, u2, w2, mdl, ke, aux)
        if ra == rb and ra == rc and ra == rd:
            for q in range(n):
                y[q] = x[q] + h6 * (ka[q] + 2.0 * kb[q] + 2.0 * kc[q] + ke[q])
        else:
            for j in range(nw):
                uu[0, j], uu[1, j], uu[2, j], uu[3, j], uu[4, j], uu[5, j] = u0[j], w0[j], u1[j], w1[j], u2[j], w2[j]
            _substeps(x, uu, dt, mdl, y, ws)
        for q in range(2 * nb):  # body coordinates and rates; also catches NaN
            if not abs(y[q]) < DIVERGENCE_BOUND:
                return n_ + 1
        for j in range(nw):
            o = 2 * nb + 3 * j
            if not (abs(y[o]) < DIVERGENCE_BOUND and abs(y[o + 1]) < DIVERGENCE_BOUND):
                return n_ + 1
    m = n_steps - rec_start
    if m >= 0 and m % stride == 0:
        u, w = np.empty(nw), np.empty(nw)
        for j in range(nw):
            if analytic:
                ang = om * (n_steps * dt) - om * shifts[j]
                u[j], w[j] = -amp * math.sin(ang), -amp * om * math.cos(ang)
            else:
                u[j], w[j] = xo[j * ns + 2 * n_steps], vo[j * ns + 2 * n_steps]
        _record(out[r * width:(r + 1) * width], y, u, w, mdl)
    return -1


@numba.njit(parallel=True, cache=True, error_model="numpy")
def _run_batch(params, geos, inv_ms, nbs, wheel_off, dts, n_steps, road_off, xo_all, vo_all, sines, y0_all, y_off,
               rec_start, stride, widths, out_off, out, status, order, bounds):
    """Run cases in parallel: worker w runs cases ``order[bounds[w]:bounds[w + 1]]`` one after another.

    Case c's wheels are rows ``wheel_off[c]:wheel_off[c + 1]`` of ``params`` (its own copy: the
    integrator writes held modes into it) and ``geos``; ``geos[:, 3]`` is each wheel's input delay
    for a sine road, s.
    """
    for w in prange(bounds.size - 1):
        for q in range(bounds[w], bounds[w + 1]):
            c = order[q]
            wa, wb = wheel_off[c], wheel_off[c + 1]
            a, b = road_off[c], road_off[c + 1]
            status[c] = _run_one(params[wa:wb], np.ascontiguousarray(geos[wa:wb, :3]), inv_ms[c], nbs[c], dts[c], n_steps[c],
                                 xo_all[a:b], vo_all[a:b], sines[c], np.ascontiguousarray(geos[wa:wb, 3]), y0_all[y_off[c]:y_off[c + 1]],
                                 rec_start[c], stride[c], out[out_off[c]:out_off[c + 1]], widths[c])


def balance(costs, n_workers: int):
    """Cases shared among workers, longest first to the least loaded (LPT): ``(order, bounds)``.

    Worker w runs ``order[bounds[w]:bounds[w + 1]]``. With cases of very different lengths (a long
    road run beside short sine cases, or 10 and 80 km/h in one sweep) an even split by count would
    leave one core idle while the other finishes. Results do not depend on the assignment.
    """
    costs = np.asarray(costs, float)
    n = max(1, min(int(n_workers), costs.size))
    loads = np.zeros(n)
    lists = [[] for _ in range(n)]
    for c in np.argsort(-costs, kind="stable"):
        w = int(np.argmin(loads))
        lists[w].append(int(c))
        loads[w] += costs[c]
    order = np.array([c for lst in lists for c in sorted(lst)], np.int64)
    bounds = np.zeros(n + 1, np.int64)
    bounds[1:] = np.cumsum([len(lst) for lst in lists])
    return order, bounds


@numba.njit(cache=True, error_model="numpy")
def peak_re_map(zd_min, zd_max, p, n):
    """max of Re(Zdot) over [zd_min, zd_max], ohm: a grid of n points, then n more around the best one."""
    best, zbest = -1.0, zd_min
    h = (zd_max - zd_min) / (n - 1)
    for q in range(n):
        z = zd_min + q * h
        re = _controller_jit(z, p)[1]
        if re > best:
            best, zbest = re, z
    lo = max(zd_min, zbest - 2 * h)
    hi = min(zd_max, zbest + 2 * h)
    h2 = (hi - lo) / (n - 1)
    for q in range(n):
        re = _controller_jit(lo + q * h2, p)[1]
        if re > best:
            best = re
    return best


def controller_mode(zd: float, p) -> int:
    """Circuit mode the controller chooses at relative velocity zd (compiled)."""
    return int(_controller_jit(float(zd), p)[0])


@numba.njit(cache=True, error_model="numpy")
def mode_transitions(zd_min, zd_max, p, n):
    """Relative velocities (m/s) in [zd_min, zd_max] where the circuit mode switches.

    The controller is memoryless: the mode is a function of Zdot alone. A grid
    of n points finds each switch, bisection places it to ~1e-13 m/s.
    """
    out = np.empty(n)
    k = 0
    h = (zd_max - zd_min) / (n - 1)
    prev = _controller_jit(zd_min, p)[0]
    for q in range(1, n):
        z = zd_min + q * h
        cur = _controller_jit(z, p)[0]
        if cur != prev:
            out[k] = _bisect_mode(z - h, z, p)
            k += 1
        prev = cur
    return out[:k]


# --------------------------------------------------------------- cases


@dataclass
class Case:
    """One prepared scenario: parameters, step, road and bookkeeping.

    The road is sampled only when the case runs (:meth:`inputs`), so a sweep
    never holds the input samples of more cases than one batch.
    """

    p: np.ndarray
    dt_s: float
    n_steps: int
    road: Road
    speed_mps: float
    y0: np.ndarray
    rec_start: int
    stride: int
    info: dict = field(default_factory=dict)

    def inputs(self):
        """Road displacement and rate on the half-step grid (2 n_steps + 1 samples each)."""
        return self.road.sample(self.speed_mps, self.dt_s, self.n_steps)

    @property
    def sine(self) -> np.ndarray:
        """(amplitude, omega) for a sine road generated inside the kernel, else (0, 0)."""
        if isinstance(self.road, SineRoad):
            return np.array([self.road.amplitude_m, 2 * math.pi * self.road.frequency_hz])
        return np.zeros(2)

    def result(self, records: np.ndarray, copy: bool = True):
        """The result object of this case's records: a :class:`Run` (a vehicle case gives its own)."""
        return Run(self, records, copy)

    # the model the kernel integrates: the quarter car is one body coordinate on one wheel
    @property
    def wheel_params(self) -> np.ndarray:
        """``(n_wheels, N_PARAMS)`` parameter rows, one per wheel."""
        return self.p.reshape(1, -1)

    @property
    def geometry(self) -> np.ndarray:
        """``(n_wheels, 4)``: each wheel's row of the body geometry ``[1, x_m, y_m]`` and its input delay, s."""
        return np.array([[1.0, 0.0, 0.0, 0.0]])

    @property
    def inv_mass(self) -> np.ndarray:
        """1/M of each body coordinate (1/kg, 1/(kg m^2)), padded to 3."""
        return np.array([self.p[L.INV_MS], 0.0, 0.0])

    n_body = 1  #: body coordinates: 1 (quarter car), 2 (half car) or 3 (full car)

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


def prepare_case(road: Road, damper: Damper | None = None, speed_kmh: float | None = None, duration_s: float | None = None,
                 vehicle: VehicleParams | None = None, generator: GeneratorParams | None = None,
                 circuit: CircuitParams | None = None, dt_s: float | None = None, record_from_s: float = 0.0,
                 stride: int = 1, name: str = "", max_input_hz: float = MAX_INPUT_HZ,
                 max_memory_mb: float = MAX_MEMORY_MB, record_dt_s: float | None = None,
                 dt_max_s: float = DT_MAX_S) -> Case:
    """Build one :class:`Case` (validated, size checked) without running it.

    Raises :class:`ParameterError` for an input frequency above ``max_input_hz`` (Hz) and for a case
    whose estimated memory exceeds ``max_memory_mb`` (MB), before anything large is allocated.
    """
    if not isinstance(road, Road):
        hint = " (road and damper swapped?)" if isinstance(road, (Damper, str)) else ""
        shown = f"{type(road).__name__} {road.name!r}" if isinstance(road, Damper) else repr(road)
        raise ParameterError(f"road = {shown}: must be a road, e.g. rs.city_road() or rs.SineRoad(0.01, 1.5){hint}")
    vehicle = vehicle or thesis_vehicle()
    damper = regenerative() if damper is None else as_damper(damper)
    generator = generator or thesis_generator()
    circuit = circuit or thesis_circuit()
    for key, value in (("speed_kmh", speed_kmh), ("duration_s", duration_s), ("dt_s", dt_s)):
        if isinstance(value, (str, bytes)):
            raise ParameterError(f"{key} = {value!r}: must be a number, not a string")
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


def run_cases(cases: list[Case], memory_mb: float = 100.0):
    """Run cases in parallel batches whose records fit in ``memory_mb``.

    Yields ``(index, records, status)`` in order; ``status`` is -1 for a
    finished run or the step at which the run diverged. ``records`` is a view
    into a buffer that the next batch reuses: copy it to keep it.
    """
    for batch in run_batches(cases, memory_mb):
        yield from batch


def run_batches(cases: list[Case], memory_mb: float = 100.0):
    """:func:`run_cases` a batch at a time: yields lists of ``(index, records, status)``.

    The records of a batch stay valid until the next batch is asked for.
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
        wheel_p = [c.wheel_params for c in chunk]
        params = np.concatenate(wheel_p)  # the batch's own copy: the kernel writes held modes into it
        geos = np.concatenate([c.geometry for c in chunk])
        wheel_off = np.zeros(len(chunk) + 1, np.int64)
        wheel_off[1:] = np.cumsum([x.shape[0] for x in wheel_p])
        inv_ms = np.stack([c.inv_mass for c in chunk])
        nbs = np.array([c.n_body for c in chunk], np.int64)
        widths = np.array([c.width for c in chunk], np.int64)
        dts = np.array([c.dt_s for c in chunk])
        nst = np.array([c.n_steps for c in chunk], np.int64)
        none = np.empty(0)
        inputs = [(none, none) if isinstance(c.road, SineRoad) else c.inputs() for c in chunk]
        sines = np.stack([c.sine for c in chunk])
        road_off = np.zeros(len(chunk) + 1, np.int64)
        road_off[1:] = np.cumsum([x.size for x, _ in inputs])
        xo_all = np.concatenate([x for x, _ in inputs])
        vo_all = np.concatenate([v for _, v in inputs])
        del inputs
        y0_all = np.concatenate([c.y0 for c in chunk])
        y_off = np.zeros(len(chunk) + 1, np.int64)
        y_off[1:] = np.cumsum([c.y0.size for c in chunk])
        rec = np.array([c.rec_start for c in chunk], np.int64)
        strides = np.array([c.stride for c in chunk], np.int64)
        out_off = np.zeros(len(chunk) + 1, np.int64)
        out_off[1:] = np.cumsum(sizes[i:j])
        out = buf[: out_off[-1]]
        status = np.full(len(chunk), -1, np.int64)
        shapes = [(c.n_body, c.wheel_params.shape[0]) for c in chunk]
        costs = np.array([c.n_steps * c.wheel_params.shape[0] for c in chunk], float)
        for shape in dict.fromkeys(shapes):  # each shape's cases on its unrolled loop, the rest on the generic one
            sel = np.array([q for q, sh in enumerate(shapes) if sh == shape], np.int64)
            order, bounds = balance(costs[sel], numba.get_num_threads())
            run = _kernels.BATCHES.get(shape, _run_batch)
            run(params, geos, inv_ms, nbs, wheel_off, dts, nst, road_off, xo_all, vo_all, sines, y0_all, y_off,
                rec, strides, widths, out_off, out, status, sel[order], bounds)
        batch = []
        for q in range(len(chunk)):
            rows = out[out_off[q]:out_off[q + 1]].reshape(-1, int(widths[q]))
            if status[q] >= 0:  # rows after the divergence were never written
                rows[:] = np.nan
            batch.append((i + q, rows, int(status[q])))
        yield batch
        i = j


def divergence_message(case: Case, step: int) -> str:
    return (f"case '{case.info['case']}' diverged at t = {step * case.dt_s:.6g} s "
            f"(|state| > {DIVERGENCE_BOUND:g} or not finite) with dt_s = {case.dt_s:g}")


# ----------------------------------------------------------------- results


class Run:
    """Result of one scenario.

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
        self.vehicle = case.info["_vehicle"]
        self.damper = case.info["_damper"]
        self.generator = case.info["_generator"]
        self.circuit = case.info["_circuit"]
        self.t = (case.rec_start + np.arange(records.shape[0]) * case.stride) * case.dt_s
        self.cols = self._columns(records, copy)
        self._df = None

    def _columns(self, rec, copy):
        from .circuit import power_split

        cols = {name: (rec[:, q].copy() if copy else rec[:, q]) for q, (name, _) in enumerate(CHANNELS)}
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
        eps = 0.25 * self.case.dt_s
        i0 = int(np.searchsorted(self.t, t_from_s - eps))
        i1 = self.t.size if t_to_s is None else int(np.searchsorted(self.t, t_to_s + eps))
        return {k: v[i0:i1] for k, v in self.cols.items()}

    def metrics(self, **kw) -> pd.Series:
        """Metrics of this run: steady-state sine metrics or random-road metrics."""
        from . import metrics

        if self.params.get("road") == "sine":
            return metrics.sine_metrics(self, **kw)
        return metrics.road_metrics(self, **kw)

    def __repr__(self):
        return f"Run({self.params['case']!r}, {self.t.size} samples, dt={self.case.dt_s:g} s)"


def simulate(road: Road, damper: Damper | None = None, speed_kmh: float | None = None, duration_s: float | None = None,
             *, vehicle=None, generator=None, circuit=None, dt_s=None, record_from_s=0.0, stride=1, name="",
             max_input_hz: float = MAX_INPUT_HZ, max_memory_mb: float = MAX_MEMORY_MB,
             record_dt_s: float | None = None) -> Run:
    """Run one scenario and return a :class:`Run` (time-indexed DataFrame in ``.df``).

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
        Parameter objects; the thesis's by default.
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
                        max_input_hz, max_memory_mb, record_dt_s)
    (_, rec, status), = run_cases([case], memory_mb=1e9)
    if status >= 0:
        raise SimulationError(divergence_message(case, status))
    return Run(case, rec)


def run_many(cases: list[Case], metric_fn, errors: str = "record") -> pd.DataFrame:
    """Run prepared cases and return one metrics row per case.

    A case that fails keeps its row, with NaN metrics and the message in
    column ``error``; finished cases are never lost. ``errors="raise"``
    raises after all cases have run instead (the message lists the failures).
    """
    if errors not in ("record", "raise"):
        raise ParameterError(f"errors = {errors!r}: must be 'record' or 'raise'")
    from concurrent.futures import ThreadPoolExecutor

    rows = [None] * len(cases)
    failures = []

    def one(item):
        idx, rec, status = item
        c = cases[idx]
        base = {k: v for k, v in c.info.items() if not k.startswith("_")}
        if status >= 0:
            msg = divergence_message(c, status)
            return idx, base | {"error": msg}, msg
        try:
            m = metric_fn(c.result(rec, copy=False))  # consumed before the buffer is reused
            return idx, base | dict(m) | {"error": ""}, None
        except Exception as exc:  # a metric that cannot be computed must not lose the sweep
            msg = f"case '{c.info['case']}': metrics failed: {exc}"
            return idx, base | {"error": msg}, msg

    # the metrics' compiled loops, FFTs and array arithmetic release the GIL: a batch's cases share the cores
    with ThreadPoolExecutor(max(1, numba.get_num_threads())) as pool:
        for batch in run_batches(cases):
            for idx, row, msg in pool.map(one, batch):  # every case of the batch done before the buffer is reused
                rows[idx] = row
                if msg:
                    failures.append(msg)
    df = pd.DataFrame(rows)
    if failures:
        warnings.warn(f"{len(failures)} of {len(cases)} cases failed: " + "; ".join(failures[:3]), RuntimeWarning,
                      stacklevel=3)
        if errors == "raise":
            raise SimulationError("; ".join(failures))
    return df


from . import _kernels  # noqa: E402  (the unrolled loops use this module's refinement and recording)
