"""The compiled integrator: classical fixed-step RK4 over a rigid body on any number of wheels.

One case is integrated by :func:`run_one` (any shape: the quarter car is one body coordinate on one
wheel, the half and full cars two and three on two and four wheels, all through
:func:`regen_suspension.model.evaluate_body`), without the GIL:
:func:`regen_suspension.simulation.run_loops` runs a batch of cases on one Python thread per core.
:mod:`regen_suspension.unrolled` writes the same main loop with one scalar per state entry for each
common shape (2.3-3.0 times faster on the quarter car, measured by ``make bench``); both call the
refinements below for a step that straddles a kink or a jump of the right-hand side.

Road inputs are sampled on the half-step grid, so the RK4 stages see the exact input. A step whose
four stages do not all see one regime (tyre contact, damper-law branch, circuit mode) is redone in
:data:`SUBSTEPS` pieces; where a mode switch can make the force jump, every switch is located
(Illinois on the held mode) and the step restarted from it, so no RK4 stage straddles a jump.

The model is ``mdl = (P, geo, inv_m, nb, hold)``: the per-wheel parameter rows (read only), the body
geometry, 1/M per body coordinate, the number of body coordinates, and the integrator's own
per-wheel record of a held circuit mode (:data:`regen_suspension._layout.FORCE_NONE` outside a
located switch).
"""
from __future__ import annotations

import math
import os

import numba
import numpy as np

from . import _layout as L
from ._twins import JIT
from .model import N_AUX

_evaluate_body_jit = JIT["evaluate_body"]
_wheel_rate_jit = JIT["wheel_rate"]
_controller_jit = JIT["controller_setting"]

#: numba's threading layer, pinned so that a machine with TBB installed runs what every other runs: GNU OpenMP
#: is thread-safe (a Dask worker may call the kernel from several threads) but not fork-safe (process pools
#: must use 'spawn'; :func:`regen_suspension.sweeps.grid_sweep` refuses 'fork'). NUMBA_THREADING_LAYER overrides.
THREADING_LAYER = numba.config.THREADING_LAYER if "NUMBA_THREADING_LAYER" in os.environ else "omp"
numba.config.THREADING_LAYER = THREADING_LAYER

DIVERGENCE_BOUND = 100.0  # |x| in m or |v| in m/s beyond which a run is called diverged
N_WHEEL_CH = 11  # recorded channels per wheel: the quarter car's channels from xu_m on

@numba.njit(cache=True, error_model="numpy", inline="always")
def _ev(y, u, w, mdl, dy, aux):
    """:func:`regen_suspension.model.evaluate_body` (compiled) for model ``mdl = (P, geo, inv_m, nb, hold)``.

    Inlined into its callers (numba's IR inlining): called as a function, unpacking the model tuple
    cost the located refinement 7 % (the voltage-switched sine sweep's integration, 3.08 s against
    2.68 s inlined, measured in one session).
    """
    return _evaluate_body_jit(y, u, w, mdl[0], mdl[1], mdl[2], mdl[3], dy, aux, mdl[4])


@numba.njit(cache=True, error_model="numpy", _nrt=False)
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
WS_LOC = 14  # _locate_in (7 rows)
WS_STEP = 21  # _located (3 rows)
WS_TRACK = 24  # _tracked_pieces, _tracked_kinked (2 rows)
WS_FIRST = 26  # _rk4_piece: the first stage's modes (:func:`_piece_modes`)
WS_ROWS = 27


# The helpers below allocate nothing and are compiled without reference counting (``_nrt=False``, as the physics:
# regen_suspension._twins.NO_REFCOUNT); only the kernels that allocate (run_one, _record) count references.
@numba.njit(cache=True, error_model="numpy", _nrt=False)
def _copy(dst, src):
    """``dst[:] = src`` for two 1-D arrays of one size, without the runtime a slice assignment asks for."""
    for q in range(dst.size):
        dst[q] = src[q]


@numba.njit(cache=True, error_model="numpy", _nrt=False)
def _quad(u0, u1, u2, s):
    """Quadratic through (0, u0), (1/2, u1), (1, u2), evaluated at s in [0, 1]."""
    return 2.0 * (s - 0.5) * (s - 1.0) * u0 - 4.0 * s * (s - 1.0) * u1 + 2.0 * s * (s - 0.5) * u2


@numba.njit(cache=True, error_model="numpy", _nrt=False)
def _interp(uu, s, u, w):
    """Road input under every wheel at fraction s of the step (rows of uu: u0, w0, u1, w1, u2, w2)."""
    for j in range(u.size):
        u[j] = _quad(uu[0, j], uu[2, j], uu[4, j], s)
        w[j] = _quad(uu[1, j], uu[3, j], uu[5, j], s)


@numba.njit(cache=True, error_model="numpy", _nrt=False)
def _rk4_piece(x, uu, sa, sc, dt, mdl, out, ws):
    """One RK4 step over [sa dt, sc dt] of the main step, road input interpolated quadratically.

    Writes the new state into ``out``; returns whether the regime changed across the stages.
    ``ws`` is the case's workspace (:func:`_workspace`).
    """
    return _piece_modes(x, uu, sa, sc, dt, mdl, out, ws, ws[0][WS_FIRST][: uu.shape[1]])[0]


@numba.njit(cache=True, error_model="numpy", _nrt=False)
def _agrees(aux, modes):
    """Whether every wheel's circuit mode in ``aux`` is ``modes[j]``."""
    for j in range(modes.size):
        if aux[j, 4] != modes[j]:
            return False
    return True


@numba.njit(cache=True, error_model="numpy", _nrt=False)
def _same(a, b):
    """Whether two wheels' mode rows are equal."""
    for j in range(a.size):
        if a[j] != b[j]:
            return False
    return True


@numba.njit(cache=True, error_model="numpy", _nrt=False)
def _piece_modes(x, uu, sa, sc, dt, mdl, out, ws, first):
    """:func:`_rk4_piece`, returning ``(changed, same)``: whether the regime changed across the stages, and
    whether every stage's every wheel was in the first stage's mode, which it writes into ``first``.

    Where no mode is held and every stage was in modes M, the piece is, to the bit, the piece with M held:
    the controller then computes the force of the mode it would have chosen
    (:func:`~regen_suspension.circuit.controller_setting`), and the regimes are the same. (No flag says what
    to check: a literal flag compiled this piece once for each of its values, 12 s more cold compile.)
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
    for j in range(first.size):
        first[j] = aux[j, 4]
    agree = True
    hh = 0.5 * h
    for q in range(n):
        t[q] = x[q] + hh * ka[q]
    rb = _ev(t, ub, wb, mdl, kb, aux)
    agree = agree and _agrees(aux, first)
    for q in range(n):
        t[q] = x[q] + hh * kb[q]
    rc = _ev(t, ub, wb, mdl, kc, aux)
    agree = agree and _agrees(aux, first)
    for q in range(n):
        t[q] = x[q] + h * kc[q]
    rd = _ev(t, uc, wc, mdl, ke, aux)
    agree = agree and _agrees(aux, first)
    h6 = h / 6.0
    for q in range(n):
        out[q] = x[q] + h6 * (ka[q] + 2.0 * kb[q] + 2.0 * kc[q] + ke[q])
    return not (ra == rb and ra == rc and ra == rd), agree


@numba.njit(cache=True, error_model="numpy", _nrt=False)
def _wheel_can_jump(p):
    """True where a mode switch makes this wheel's right-hand side jump (not merely kink).

    The voltage-switched and as-printed policies and the fixed Re make the force jump at the
    threshold; with the coil inductance the force is continuous but di/dt jumps. The converter
    presents one resistance in both modes: nothing jumps at its switch. The condition is
    :func:`~regen_suspension.model.pack_params`' ``KINK_MODE`` bit.
    """
    k = p[L.KINKS]
    return k > 0.0 and k != L.KINK_CLAMP


@numba.njit(cache=True, error_model="numpy", _nrt=False)
def _force_can_jump(P):
    """True where any wheel's right-hand side can jump at a mode switch."""
    for j in range(P.shape[0]):
        if _wheel_can_jump(P[j]):
            return True
    return False


@numba.njit(cache=True, error_model="numpy", _nrt=False)
def _kinked_pieces(x, uu, sa, sc, dt, mdl, out, ws):
    """RK4 over [sa, sc] of the step; redone in SUBSTEPS pieces when its stages see a kink."""
    if _rk4_piece(x, uu, sa, sc, dt, mdl, out, ws):
        _pieces(x, uu, sa, sc, dt, mdl, out, ws)


@numba.njit(cache=True, error_model="numpy", _nrt=False)
def _pieces(x, uu, sa, sc, dt, mdl, out, ws):
    """RK4 over [sa, sc] of the step in SUBSTEPS equal pieces (result in ``out``)."""
    cur = ws[0][WS_PIECE][: x.size]
    _copy(cur, x)
    for m in range(SUBSTEPS):
        qa = sa + (sc - sa) * m / SUBSTEPS
        qc = sa + (sc - sa) * (m + 1.0) / SUBSTEPS
        _rk4_piece(cur, uu, qa, qc, dt, mdl, out, ws)
        _copy(cur, out)


@numba.njit(cache=True, error_model="numpy", _nrt=False)
def _tracked_pieces(x, uu, sa, sc, dt, mdl, out, ws, modes):
    """:func:`_pieces` over [sa, sc] with the modes ``modes`` held, to the bit; returns whether no piece held them.

    Each piece runs with no mode held (the hold must be released) and is kept where its stages all chose
    ``modes`` (:func:`_piece_modes`): it is then the held piece. A piece whose stages did not is run again
    with the modes held. Where every piece was kept, the result is also :func:`_pieces` with no mode held.
    """
    cur = ws[0][WS_TRACK][: x.size]
    first = ws[0][WS_TRACK + 1][: modes.size]
    _copy(cur, x)
    kept = True
    for m in range(SUBSTEPS):
        qa = sa + (sc - sa) * m / SUBSTEPS
        qc = sa + (sc - sa) * (m + 1.0) / SUBSTEPS
        if not (_piece_modes(cur, uu, qa, qc, dt, mdl, out, ws, first)[1] and _same(first, modes)):
            _held(mdl[4], modes)
            _rk4_piece(cur, uu, qa, qc, dt, mdl, out, ws)
            _release(mdl[4])
            kept = False
        _copy(cur, out)
    return kept


@numba.njit(cache=True, error_model="numpy", _nrt=False)
def _tracked_kinked(x, uu, sa, sc, dt, mdl, out, ws, modes):
    """:func:`_kinked_pieces` with the modes ``modes`` held, to the bit; returns whether it is also the one with none held.

    As :func:`_tracked_pieces`: run with no mode held (the hold must be released) wherever the stages
    chose ``modes``; the whole held refinement where the first piece's did not.
    """
    first = ws[0][WS_TRACK + 1][: modes.size]
    changed, same = _piece_modes(x, uu, sa, sc, dt, mdl, out, ws, first)
    if not (same and _same(first, modes)):
        _held(mdl[4], modes)
        _kinked_pieces(x, uu, sa, sc, dt, mdl, out, ws)
        _release(mdl[4])
        return False
    if changed:
        return _tracked_pieces(x, uu, sa, sc, dt, mdl, out, ws, modes)
    return True


@numba.njit(cache=True, error_model="numpy", _nrt=False)
def switch_velocity(za, zb, p):
    """Relative velocity (m/s) between za and zb at which the circuit mode switches.

    Closed form where the mode follows ``|E_in| > E_ch`` (voltage-switched and as-printed policies,
    fixed Re): ``|Zdot| = E_ch / k``. Otherwise (the feasible policy with inductance) bisection on
    the memoryless controller, to ~1e-15 m/s.
    """
    if p[L.KIND] == L.KIND_FIXED_RE or p[L.POLICY] != L.POLICY_FEASIBLE:
        z0 = p[L.E_SWITCH] / p[L.K_MOTOR]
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


@numba.njit(cache=True, error_model="numpy", _nrt=False)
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


@numba.njit(cache=True, error_model="numpy", _nrt=False)
def _held(hold, modes):
    """Hold every wheel's circuit mode ``modes[j]`` (its force law continued past its switch)."""
    for j in range(hold.size):
        hold[j] = L.FORCE_CHARGING if modes[j] == L.MODE_CHARGING else L.FORCE_SHUNT


@numba.njit(cache=True, error_model="numpy", _nrt=False)
def _release(hold):
    """Let the controller choose every wheel's mode again."""
    for j in range(hold.size):
        hold[j] = L.FORCE_NONE


@numba.njit(cache=True, error_model="numpy", _nrt=False)
def _modes_at(x, u, w, mdl, modes, ws):
    """Every wheel's circuit mode in state x (no mode held)."""
    _release(mdl[4])
    d = ws[0][WS_MODES][: x.size]
    aux = ws[1][1]
    _ev(x, u, w, mdl, d, aux)
    for j in range(modes.size):
        modes[j] = aux[j, 4]


@numba.njit(cache=True, error_model="numpy", _nrt=False)
def _crossing(x, uu, s, sc, dt, mdl, j, ga, gb, zs, y, qb, ws):
    """Fraction of the step in [s, sc] where wheel j's Zdot reaches zs (Illinois on the held integration).

    The first point is the root of the cubic Hermite through g = Zdot - zs and its rate at both ends (the
    held right-hand side at x and at y: two evaluations, :func:`_hermite_root`), 2e-7 of the step from the
    switch on a whole step at 9 Hz; the second is twice the cubic's Newton step from it, just past the
    switch, so the two bracket it within that distance and the chord closes on it. Where a point lands on
    zs to the last bit, the next one is half of SWITCH_TOL past it (the chord would stay where it is). A
    located switch took 4.3 integrations to the fraction in place of 8.1 with the chord alone (fixed Re,
    city road, 60 km/h, whole steps).

    ``y``: the held integration's state at sc. The held state at the returned fraction goes into ``qb``
    (the integration that found it, kept rather than run again).

    The fraction returned is strictly past zs, on the switched side, so that the mode the controller
    chooses there is the new one. A point exactly at zs is not past it: the controller's strict
    ``|E_in| > E_ch`` still chooses the shunt there, so a switch into charging restarted from it would run
    its first stage in the shunt, and the rest of the step would straddle the jump. The search lands on zs to
    the last bit often: stopping there had put 176 of the 361 switches into charging of a fixed-Re case at
    9 Hz (20 s) off by 2.3e-6 to 3.4e-5 m/s of the wheel's velocity in their step.
    """
    q = ws[0][WS_CROSS][: x.size]
    rows, aux = ws[0], ws[1][0]
    nw = mdl[0].shape[0]
    u, w = rows[WS_UA][:nw], rows[WS_UA + 1][:nw]  # free until the first piece below
    _interp(uu, s, u, w)
    _ev(x, u, w, mdl, q, aux)
    da = _wheel_rate_jit(q, j, mdl[1], mdl[3])  # d(Zdot)/dt at both ends, the mode held
    _interp(uu, sc, u, w)
    _ev(y, u, w, mdl, q, aux)
    db = _wheel_rate_jit(q, j, mdl[1], mdl[3])
    span = sc - s
    th, slope = _hermite_root(ga, gb, span * dt * da, span * dt * db)
    _copy(qb, y)
    a, b = s, sc
    side = 0
    cp, gp = s, ga
    for _it in range(60):
        if b - a <= SWITCH_TOL:
            break
        if _it == 0:  # the root of the cubic through both ends' values and slopes
            c = s + th * span
        elif ga == 0.0:  # a is on zs to the last bit: the switched side is just past it (the chord would stay at a)
            c = a + 0.5 * SWITCH_TOL
        elif _it == 1:  # twice the cubic's Newton step from there: just past the root, which the two then bracket
            c = cp - 2.0 * gp * span / slope
        else:
            c = (a * gb - b * ga) / (gb - ga)
        if not (a < c < b):
            c = 0.5 * (a + b)
        _kinked_pieces(x, uu, s, c, dt, mdl, q, ws)
        gc = _wheel_rate_jit(q, j, mdl[1], mdl[3]) - zs
        if gc != 0.0 and (gc > 0.0) == (gb > 0.0):  # past the switch velocity: the switched side
            b, gb = c, gc
            _copy(qb, q)
            if side == 1:
                ga *= 0.5
            side = 1
        else:  # short of it, or exactly at it, which is not past it either (see above)
            a, ga = c, gc
            if side == -1:
                gb *= 0.5  # Illinois: halve the retained end's value
            side = -1
        cp, gp = c, gc
    return b


@numba.njit(cache=True, error_model="numpy", _nrt=False)
def _hermite_root(g0, g1, d0, d1):
    """Root in (0, 1) of the cubic Hermite through (0, g0) and (1, g1) with slopes d0 and d1 (g0, g1 of opposite
    signs), and the cubic's slope there: Newton from the chord's root, kept inside the cubic's sign change."""
    lo, hi = 0.0, 1.0
    t = g0 / (g0 - g1)
    d = g1 - g0
    for _ in range(60):  # Newton converges in 2-4 on the nearly linear crossings; bisection bounds the rest
        t2 = t * t
        t3 = t2 * t
        h = (2.0 * t3 - 3.0 * t2 + 1.0) * g0 + (t3 - 2.0 * t2 + t) * d0 + (3.0 * t2 - 2.0 * t3) * g1 + (t3 - t2) * d1
        d = (6.0 * t2 - 6.0 * t) * (g0 - g1) + (3.0 * t2 - 4.0 * t + 1.0) * d0 + (3.0 * t2 - 2.0 * t) * d1
        if (h > 0.0) == (g0 > 0.0):
            lo = t
        else:
            hi = t
        tn = t - h / d
        if not (lo < tn < hi):
            tn = 0.5 * (lo + hi)
        if abs(tn - t) <= 1e-15:
            return tn, d
        t = tn
    return t, d


@numba.njit(cache=True, error_model="numpy", _nrt=False)
def _locate_in(x_in, uu, sa, sc, dt, mdl, modes0, agree0, out, ws, whole):
    """RK4 over [sa, sc] of the step with each mode switch located and restarted from; returns sc, or where
    the rest of the step is still to be located piece by piece (``whole`` only).

    Every wheel's mode at the piece's start is held (its force law continued smoothly,
    ``hold[j]``, the model's fifth entry) and integrated to the piece's end; for each wheel whose mode there
    differs, the time at which its Zdot reaches the switch velocity (:func:`switch_velocity`) is
    found by the Illinois method on the held integration. The state is advanced to the earliest
    such switch, that wheel's mode changes, and the piece resumes from there. No RK4 stage then
    straddles a jump, and RK4 keeps its order. Every hold is released before returning.

    ``modes0``: every wheel's mode at the start; ``agree0``: whether every stage of the piece with no mode
    held, which :func:`_located` ran and saw change regime, chose those modes. The work that gives the
    same numbers is not done twice: a held integration runs with no mode held wherever its stages choose
    the held modes (:func:`_tracked_kinked`), and is then also the integration with none held; the
    crossing's integration to the switch is kept (:func:`_crossing`).

    ``whole``: [sa, sc] is the whole step, which :func:`_located` hands over first. Where its held
    integration from the last switch (or the start) ends in the mode it started in, while some stage chose
    another (a shunt band entered and left again, or a mode that a stage touched), the state and the
    fraction reached are returned unrefined: :func:`_located_pieces` locates the rest piece by piece.
    """
    P, geo, nb, hold = mdl[0], mdl[1], mdl[3], mdl[4]
    nw = P.shape[0]
    rows = ws[0]
    x = rows[WS_LOC][: x_in.size]
    _copy(x, x_in)
    y = rows[WS_LOC + 1][: x_in.size]
    modes, end, zs = rows[WS_LOC + 2][:nw], rows[WS_LOC + 3][:nw], rows[WS_LOC + 4][:nw]
    qb, qbest = rows[WS_LOC + 5][: x_in.size], rows[WS_LOC + 6][: x_in.size]
    _copy(modes, modes0)
    s = sa
    for _k in range(MAX_SWITCHES):
        _release(hold)
        if _k > 0:
            kept = _tracked_kinked(x, uu, s, sc, dt, mdl, y, ws, modes)
        elif agree0:  # the held piece is the one _located ran, whose stages changed regime: its pieces
            kept = _tracked_pieces(x, uu, s, sc, dt, mdl, y, ws, modes)
        else:
            _held(hold, modes)
            _kinked_pieces(x, uu, s, sc, dt, mdl, y, ws)
            kept = False
        _modes_at(y, uu[4], uu[5], mdl, end, ws)
        same = True
        for j in range(nw):
            if end[j] != modes[j]:
                same = False
                zs[j] = switch_velocity(_wheel_rate_jit(x, j, geo, nb), _wheel_rate_jit(y, j, geo, nb), P[j])
        if same:  # no net switch: a kink only (tyre, law branch, Re clamp)
            if kept:  # the held integration ran with no mode held
                _copy(out, y)
            elif whole:  # perhaps a band crossed within the rest: located piece by piece
                _copy(out, x)
                return s
            else:
                _kinked_pieces(x, uu, s, sc, dt, mdl, out, ws)
            return sc
        _held(hold, modes)
        best, first = sc, -1
        for j in range(nw):
            if end[j] != modes[j]:
                za = _wheel_rate_jit(x, j, geo, nb)
                zb = _wheel_rate_jit(y, j, geo, nb)
                b = _crossing(x, uu, s, sc, dt, mdl, j, za - zs[j], zb - zs[j], zs[j], y, qb, ws)
                if first < 0 or b < best:
                    best, first = b, j
                    _copy(qbest, qb)
        _copy(x, qbest)
        s = best
        modes[first] = end[first]
        if s >= sc:
            _release(hold)
            _copy(out, x)
            return sc
    _release(hold)
    if whole:
        _copy(out, x)
        return s
    _kinked_pieces(x, uu, s, sc, dt, mdl, out, ws)
    return sc


WHOLE, PART = np.bool_(True), np.bool_(False)  # _locate_in's flag, a boolean, not a literal: one compile


@numba.njit(cache=True, error_model="numpy", _nrt=False)
def _located(x, uu, dt, mdl, out, ws):
    """A step across which the right-hand side can jump, seen to straddle a kink or a jump.

    Where some stage of the step chose another circuit mode than its first and every wheel is a fixed-Re
    generator without inductance (:func:`_held_smooth`), the step is located whole (:func:`_locate_in`):
    held to its end, each switch found and restarted from, as long as each held integration ends in
    another mode than it started (a net switch). Every other step, and the rest of a step whose held
    integration came back to its mode, goes to :func:`_located_pieces`, which catches a shunt band that
    Zdot crosses and leaves again within a piece. Located whole,
    a voltage-switched controlled case (discontinuous asymmetric law, sine 14.1 Hz) was off by 0.40 % in
    disp_trans at the default step from its value at an eighth of it, against 0.0013 % piece by piece; the step-rule study's off-road inductance case (50 km/h)
    moved its rms_pog_minus_por_w by 3.0e-3 under a halved step, against 3.3e-4 piece by piece. Why the
    pieces matter there (a kink of Re's law, the current's transient inside the held step) is not tested
    separately. A fixed-Re wheel with no coil state has no law kink in a held mode, and there halving moves no metric
    by more than 3.4e-8 either way. Locating the whole step first, not each of its SUBSTEPS pieces,
    spares a fixed-Re switch the pieces' work: with the seeded search (:func:`_crossing`) a switch costs
    6.3 RK4 pieces against 11.9 (300 ohm, city road, 60 km/h), the same order and tolerance; no RK4
    stage straddles a jump either way.
    """
    y = ws[0][WS_STEP + 1][: x.size]
    modes = ws[0][WS_STEP + 2][: mdl[0].shape[0]]
    _release(mdl[4])
    agree = _piece_modes(x, uu, 0.0, 1.0, dt, mdl, y, ws, modes)[1]  # the step's own stages: their modes
    if agree or not _held_smooth(mdl[0]):
        _located_pieces(x, uu, 0.0, dt, mdl, out, ws)
        return
    s = _locate_in(x, uu, 0.0, 1.0, dt, mdl, modes, agree, out, ws, WHOLE)
    if s < 1.0:
        _located_pieces(out, uu, s, dt, mdl, out, ws)


@numba.njit(cache=True, error_model="numpy", _nrt=False)
def _held_smooth(P):
    """True where every wheel is a fixed-Re generator with no coil state: smooth between its switches."""
    for j in range(P.shape[0]):
        if P[j][L.KIND] != L.KIND_FIXED_RE or P[j][L.L_E] > 0.0:
            return False
    return True


@numba.njit(cache=True, error_model="numpy", _nrt=False)
def _located_pieces(x, uu, s0, dt, mdl, out, ws):
    """[s0, 1] of the step in SUBSTEPS equal pieces, the switches located in each (``x`` may be ``out``).

    A piece whose stages all see one regime is kept; otherwise :func:`_locate_in` redoes it. The
    pieces catch a shunt band that Zdot crosses and leaves again within the step (the mode at its
    two ends is then the same), which a located step would take for a kink.
    """
    cur = ws[0][WS_STEP][: x.size]
    y = ws[0][WS_STEP + 1][: x.size]
    modes = ws[0][WS_STEP + 2][: mdl[0].shape[0]]
    _copy(cur, x)
    for m in range(SUBSTEPS):
        sa = s0 + (1.0 - s0) * m / SUBSTEPS
        sc = s0 + (1.0 - s0) * (m + 1.0) / SUBSTEPS
        _release(mdl[4])
        changed, agree = _piece_modes(cur, uu, sa, sc, dt, mdl, y, ws, modes)
        if changed:
            _locate_in(cur, uu, sa, sc, dt, mdl, modes, agree, y, ws, PART)
        _copy(cur, y)
    _copy(out, cur)


@numba.njit(cache=True, error_model="numpy", _nrt=False)
def _substeps(x, uu, dt, mdl, out, ws):
    """Redo a step that straddles a kink in SUBSTEPS pieces, or locate the switch where the force jumps."""
    if _force_can_jump(mdl[0]):
        _located(x, uu, dt, mdl, out, ws)
    else:
        _pieces(x, uu, 0.0, 1.0, dt, mdl, out, ws)  # the full step was seen to straddle


@numba.njit(cache=True, nogil=True, error_model="numpy")  # a thread per case: simulation.run_loops
def run_one(P, geo, inv_m, nb, dt, n_steps, xo, vo, sine, shifts, y0, rec_start, stride, out, width, y_end):
    """Integrate one case (any model) with RK4; return -1, or the step at which it diverged.

    Road input: wheel j's samples ``xo[j ns:(j + 1) ns]``, ``vo[...]`` on the half-step grid
    (``ns = 2 n_steps + 1``), or, when ``sine = (amplitude, omega)`` has omega > 0, the sine
    delayed by ``shifts[j]`` seconds, generated on the fly by rotation (re-anchored every 256
    steps; error ~1e-15).

    A step whose four stages do not all see the same regime (tyre contact, damper-law branch,
    circuit mode, at any wheel) straddles a kink of the right-hand side, where RK4 loses its
    order; that step is redone as SUBSTEPS smaller steps, or, where the force can jump, with every jump located
    (:func:`_located`). The first
    stage of each step is also the record of the state it starts from, so recording costs no
    extra evaluation. ``out`` is the case's flat record buffer, ``width`` channels per row.
    ``y_end``: the state after the last step goes there (an empty array: nowhere), so a run can
    go on from it (:mod:`regen_suspension.streamed`).
    """
    mdl = (P, geo, inv_m, nb, np.zeros(P.shape[0], np.int64))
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
    if y_end.size == n:
        _copy(y_end, y)
    return -1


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

