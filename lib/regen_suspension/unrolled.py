"""The RK4 main loop unrolled for each common model shape, written from one template when first needed.

The generic kernel (:func:`regen_suspension.integrator.run_one`) keeps the state in small arrays,
which costs it 2.3 and 3.0 times the unrolled loop's time on a slider's quarter-car road case and on
the library sweep, and 1.24 times on a full-car road case (``make bench``, key ``unrolled_speedup``,
2026-12-24, once neither counted array references: :data:`regen_suspension._twins.NO_REFCOUNT`;
before, 3.4, 4.2 and 1.7). The same loop
written with one scalar per state entry and per wheel input keeps everything in registers, and the
quarter car's plain step and its RK4 piece (``piece_1_1``) inline the wheel's physics in their four stages
(:data:`regen_suspension._twins.JIT_INLINE`). This
module emits that loop for each shape (body coordinates, wheels) of :data:`SHAPES`, with the very
operations, in the very order, of the generic kernel, so the results are bit-identical (tested). A
step across a kink is redone as SUBSTEPS calls of the shape's RK4 piece
(:func:`~regen_suspension.integrator._pieces`), where no wheel's force can jump; where one can, the
step goes to the shape's located refinement (:func:`located_source`: the generic
:func:`~regen_suspension.integrator._located` with the state in scalars: a fixed-Re case on the
city road switches mode in 1 to 2.5 % of its steps, and each located switch costs tens of RK4 pieces).

Nothing generated is kept in the package: :func:`runs` writes the source into this process's
compiled-code folder (:func:`regen_suspension.jit_cache.cache_folder`, named after the code key,
which covers this template and everything the loop calls), imports it from there and caches its
compiled code beside it. An edit gives a new key, hence a new file and a fresh compile.
"""
from __future__ import annotations

import functools
import importlib.util
import os
import sys

from . import jit_cache
from .integrator import N_WHEEL_CH
from .model import N_AUX, REGIME_BASE

#: (body coordinates, wheels): the quarter car, the half car and the full car
SHAPES = ((1, 1), (2, 2), (3, 4))
MODULE = "regen_suspension._unrolled_kernels"  #: the name the written module is imported under

HEADER = f'''"""The RK4 main loop of every model shape, unrolled. Written by regen_suspension.unrolled: do not edit.

See :mod:`regen_suspension.unrolled` for what this is and why it exists.
"""
import math

import numba
import numpy as np

from regen_suspension import _layout as L
from regen_suspension import integrator as S
from regen_suspension._twins import JIT, JIT_INLINE

_wheel_terms = JIT["wheel_terms"]
_wheel_terms_inline = JIT_INLINE["wheel_terms"]  # the quarter car's plain step (see _twins.JIT_INLINE)
N_AUX = {N_AUX}
HOLD_NONE = np.int64(L.FORCE_NONE)  # one integer type for every hold, so each function compiles once
HOLD_SHUNT = np.int64(L.FORCE_SHUNT)
HOLD_CHARGING = np.int64(L.FORCE_CHARGING)
WHEEL = tuple(np.int64(j) for j in range({max(nw for _, nw in SHAPES)}))  # a wheel as int64, not a literal: one compile
TOP, NOT_TOP = np.bool_(True), np.bool_(False)  # tracked_'s flag, a boolean, not a literal: one compile
WHOLE, PART = S.WHOLE, S.PART  # locate_in_'s flag: the whole step, or a piece of it
'''


def _ev(lines, ind, stage, state, u, w, nb, nw, keep_aux, hold=None, fn="_wheel_terms", mode=None):
    """Lines evaluating the right-hand side at ``state`` into ``d<stage><q>`` and regime ``r<stage>``.

    ``hold``: the names of the wheels' held circuit modes (none: the controller chooses); ``fn``: the name
    of the wheel's function (``_wheel_terms_inline`` in the quarter car's plain step); ``mode``: a prefix
    under which each wheel's circuit mode is kept (``<mode><j>``), where ``keep_aux`` keeps none.
    """
    pad = " " * ind
    lines.append(f"{pad}gb0 = 0.0")
    if nb > 1:
        lines.append(f"{pad}gb1 = 0.0")
    if nb > 2:
        lines.append(f"{pad}gb2 = 0.0")
    lines.append(f"{pad}r{stage} = 0")
    for j in range(nw):
        o = 2 * nb + 3 * j
        lines.append(f"{pad}zb = {state[0]}")  # geo[j, 0] = 1, as in evaluate_body
        lines.append(f"{pad}vb = {state[1]}")
        for k in range(1, nb):
            lines.append(f"{pad}zb += g{j}_{k} * {state[2 * k]}")
            lines.append(f"{pad}vb += g{j}_{k} * {state[2 * k + 1]}")
        md = f"{mode}{j}" if mode else "_md"
        aux = (f"fd{j}, tg{j}, cu{j}, rr{j}, md{j}, ft{j}" if keep_aux else f"_fd, _tg, _cu, _rr, {md}, _ft")
        held = f", {hold[j]}" if hold else ""
        lines.append(f"{pad}f, accu, di, {aux}, rj = {fn}(zb, vb, {state[o]}, {state[o + 1]}, {state[o + 2]}, "
                     f"{u[j]}, {w[j]}, p{j}{held})")
        lines.append(f"{pad}gb0 -= f")
        for k in range(1, nb):
            lines.append(f"{pad}gb{k} -= g{j}_{k} * f")
        lines.append(f"{pad}d{stage}{o} = {state[o + 1]}")
        lines.append(f"{pad}d{stage}{o + 1} = accu")
        lines.append(f"{pad}d{stage}{o + 2} = di")
        lines.append(f"{pad}r{stage} += rj * {REGIME_BASE ** j}")
    for k in range(nb):
        lines.append(f"{pad}d{stage}{2 * k} = {state[2 * k + 1]}")
        lines.append(f"{pad}d{stage}{2 * k + 1} = gb{k} * im{k}")


def _inputs(lines, pad, nw, fractions):
    """Lines interpolating every wheel's road input ``u``/``w`` at the piece's three stage fractions.

    ``fractions``: the names of the start, middle and end fractions of the step; the values go to
    ``ua_j, wa_j`` (start), ``ub_j, wb_j``, ``uc_j, wc_j``, by the quadratic of
    :func:`~regen_suspension.integrator._quad` through the step's inputs ``u0_j, u1_j, u2_j``.
    """
    for tag, sv in zip("abc", fractions):
        for j in range(nw):
            for x in ("u", "w"):
                lines.append(f"{pad}{x}{tag}_{j} = 2.0 * ({sv} - 0.5) * ({sv} - 1.0) * {x}0_{j} - 4.0 * {sv} * ({sv} - 1.0) "
                             f"* {x}1_{j} + 2.0 * {sv} * ({sv} - 0.5) * {x}2_{j}")


def _hot(nw: int) -> str:
    """The wheel function a shape's plain step and RK4 piece call: the quarter car's inlined (``_twins.JIT_INLINE``)."""
    return "_wheel_terms_inline" if nw == 1 else "_wheel_terms"


def _step_inputs(nw: int) -> list[str]:
    """The names of every wheel's road inputs over the step (``u0_j, w0_j, u1_j, ..``), in ``UU``'s order."""
    return [f"{x}{i}_{j}" for j in range(nw) for i in range(3) for x in ("u", "w")]


def _tup(names) -> str:
    """A tuple expression of ``names`` (a one-tuple keeps its comma)."""
    return "(" + ", ".join(names) + ("," if len(names) == 1 else "") + ")"


def located_source(nb: int, nw: int) -> str:
    """The located refinement of one shape, one scalar per entry: ``located_<nb>_<nw>`` and its helpers.

    The same algorithm, operations and order as :func:`~regen_suspension.integrator._located`
    (RK4 pieces with every mode switch located by the Illinois method on the held integration), the
    state and the inputs passed as tuples instead of the workspace's rows, the held modes as a tuple
    instead of the model's hold array. Bit-identical to the generic refinement (tested).
    """
    n = 2 * nb + 3 * nw
    S_ = f"{nb}_{nw}"
    xs = [f"x{q}" for q in range(n)]
    uu = _step_inputs(nw)
    hs = [f"hd{j}" for j in range(nw)]
    ctx = [f"    p{j} = P[{j}]" for j in range(nw)]
    ctx += [f"    g{j}_{k} = geo[{j}, {k}]" for j in range(nw) for k in range(1, nb)]  # geo[j, 0] = 1
    ctx += [f"    im{k} = inv_m[{k}]" for k in range(nb)]
    unpack = [f"    {', '.join(xs)}, = X", f"    {', '.join(uu)}, = UU"]
    none = _tup(["HOLD_NONE"] * nw)
    jit = "@numba.njit(cache=True, error_model=\"numpy\", _nrt=False)"  # they allocate nothing: _twins.NO_REFCOUNT
    L = []
    a = L.append

    # one RK4 piece over [sa, sc] of the step, S._rk4_piece, also telling what S._piece_modes tells: one function
    # for the held and the free pieces (three had cost the full car's cold compile 8 s more, measured)
    a(jit)
    a(f"def piece_{S_}(X, UU, sa, sc, dt, H, P, geo, inv_m):")
    a(f'    """:func:`~regen_suspension.integrator._rk4_piece`, {nb} body coordinate(s) on {nw} wheel(s): ``(state, '
      'changed, same, modes)``: whether the regime changed across the stages, whether every stage\'s modes were '
      'the first stage\'s, and those (:func:`~regen_suspension.integrator._piece_modes`)."""')
    L += ctx + unpack
    a(f"    {', '.join(hs)}, = H")
    a("    h = (sc - sa) * dt")
    a("    sb = 0.5 * (sa + sc)")
    _inputs(L, "    ", nw, ("sa", "sb", "sc"))
    ts = [f"t{q}" for q in range(n)]
    stage = lambda nm, st, tag: _ev(L, 4, nm, st, [f"u{tag}_{j}" for j in range(nw)],  # noqa: E731
                                    [f"w{tag}_{j}" for j in range(nw)], nb, nw, False, hs, fn=_hot(nw), mode=f"md{nm}_")
    stage("a", xs, "a")
    a("    hh = 0.5 * h")
    L += [f"    t{q} = x{q} + hh * da{q}" for q in range(n)]
    stage("b", ts, "b")
    L += [f"    t{q} = x{q} + hh * db{q}" for q in range(n)]
    stage("c", ts, "b")
    L += [f"    t{q} = x{q} + h * dc{q}" for q in range(n)]
    stage("e", ts, "c")
    a("    h6 = h / 6.0")
    a("    return (" + _tup([f"x{q} + h6 * (da{q} + 2.0 * db{q} + 2.0 * dc{q} + de{q})" for q in range(n)])
      + ", not (ra == rb and ra == rc and ra == re), "
      + " and ".join(f"md{g}_{j} == mda_{j}" for g in "bce" for j in range(nw)) + ", "
      + _tup([f"mda_{j}" for j in range(nw)]) + ")")
    agrees = lambda m, M: " and ".join(f"{m}[{j}] == {M}[{j}]" for j in range(nw))  # noqa: E731
    a("\n")

    # S._kinked_pieces: the piece, redone in SUBSTEPS pieces when its stages see a kink (S._pieces, its loop here: a
    # function of its own costs each caller a linked copy of the piece, 3-4 s more of the full car's cold compile)
    a(jit)
    a(f"def kinked_{S_}(X, UU, sa, sc, dt, H, P, geo, inv_m):")
    a('    """:func:`~regen_suspension.integrator._kinked_pieces` for this shape."""')
    a(f"    Y, changed, _s, _m = piece_{S_}(X, UU, sa, sc, dt, H, P, geo, inv_m)")
    a("    if not changed:")
    a("        return Y")
    a("    cur = X")
    a("    for m in range(S.SUBSTEPS):")
    a("        qa = sa + (sc - sa) * m / S.SUBSTEPS")
    a("        qc = sa + (sc - sa) * (m + 1.0) / S.SUBSTEPS")
    a(f"        cur, _c, _s, _m = piece_{S_}(cur, UU, qa, qc, dt, H, P, geo, inv_m)")
    a("    return cur")

    # S._tracked_kinked, and S._tracked_pieces where the first piece is known (top): the held refinement, run with
    # no mode held wherever its stages chose the held modes M (H: M held); ``(state, kept)``
    a(jit)
    a(f"def tracked_{S_}(X, UU, sa, sc, dt, M, H, top, P, geo, inv_m):")
    a('    """:func:`~regen_suspension.integrator._tracked_kinked` for this shape, or, with ``top`` (the first piece '
      'with no mode held seen to agree with M and to change regime), :func:`~regen_suspension.integrator.'
      '_tracked_pieces`: ``(state, kept)``."""')
    a("    if not top:")
    a(f"        Y, changed, same, ma = piece_{S_}(X, UU, sa, sc, dt, {none}, P, geo, inv_m)")
    a(f"        if not (same and {agrees('ma', 'M')}):")
    a(f"            return kinked_{S_}(X, UU, sa, sc, dt, H, P, geo, inv_m), False")
    a("        if not changed:")
    a("            return Y, True")
    a("    cur = X")
    a("    kept = True")
    a("    for m in range(S.SUBSTEPS):")
    a("        qa = sa + (sc - sa) * m / S.SUBSTEPS")
    a("        qc = sa + (sc - sa) * (m + 1.0) / S.SUBSTEPS")
    a(f"        y, _c, same, ma = piece_{S_}(cur, UU, qa, qc, dt, {none}, P, geo, inv_m)")
    a(f"        if not (same and {agrees('ma', 'M')}):")
    a(f"            y, _c, _s, _m = piece_{S_}(cur, UU, qa, qc, dt, H, P, geo, inv_m)")
    a("            kept = False")
    a("        cur = y")
    a("    return cur, kept")

    # S._modes_at: every wheel's circuit mode, none held
    a("\n")
    a(jit)
    a(f"def modes_{S_}(X, U, W, P, geo, inv_m):")
    a('    """:func:`~regen_suspension.integrator._modes_at` for this shape."""')
    L += ctx
    a(f"    {', '.join(xs)}, = X")
    a(f"    {', '.join(f'u_{j}' for j in range(nw))}, = U")
    a(f"    {', '.join(f'w_{j}' for j in range(nw))}, = W")
    _ev(L, 4, "m", xs, [f"u_{j}" for j in range(nw)], [f"w_{j}" for j in range(nw)], nb, nw, True)
    a("    return " + _tup([f"md{j}" for j in range(nw)]))

    # model.wheel_rate: wheel j's Zdot
    a("\n")
    a(jit)
    a(f"def rate_{S_}(X, j, geo):")
    a('    """:func:`~regen_suspension.model.wheel_rate` for this shape."""')
    a(f"    {', '.join(xs)}, = X")
    for j in range(nw):
        a(f"    if j == {j}:")
        a("        vb = x1")  # geo[j, 0] = 1, as in wheel_rate
        for k in range(1, nb):
            a(f"        vb += geo[{j}, {k}] * x{2 * k + 1}")
        a(f"        return vb - x{2 * nb + 3 * j + 1}")
    a("    return math.nan")

    # the right-hand side with the modes H held: the slopes that seed S._crossing
    a("\n")
    a(jit)
    a(f"def deriv_{S_}(X, U, W, H, P, geo, inv_m):")
    a('    """The derivative of the state X, the modes H held (:func:`~regen_suspension.integrator._ev`)."""')
    L += ctx
    a(f"    {', '.join(xs)}, = X")
    a(f"    {', '.join(f'u_{j}' for j in range(nw))}, = U")
    a(f"    {', '.join(f'w_{j}' for j in range(nw))}, = W")
    a(f"    {', '.join(hs)}, = H")
    _ev(L, 4, "v", xs, [f"u_{j}" for j in range(nw)], [f"w_{j}" for j in range(nw)], nb, nw, False, hs,
        fn=_hot(nw))
    a("    return " + _tup([f"dv{q}" for q in range(n)]))

    # S._crossing: where wheel j's Zdot reaches zs, Illinois on the held integration; the held state there too
    a("\n")
    a(jit)
    a(f"def crossing_{S_}(X, UU, s, sc, dt, H, j, ga, gb, zs, Y, P, geo, inv_m):")
    a('    """:func:`~regen_suspension.integrator._crossing` for this shape: ``(fraction, state there)``."""')
    a(f"    {', '.join(uu)}, = UU")
    _inputs(L, "    ", nw, ("s", "sc"))  # ua_j, wa_j at s; ub_j, wb_j at sc
    ua, wa = _tup([f"ua_{j}" for j in range(nw)]), _tup([f"wa_{j}" for j in range(nw)])
    ub, wb = _tup([f"ub_{j}" for j in range(nw)]), _tup([f"wb_{j}" for j in range(nw)])
    a(f"    da = rate_{S_}(deriv_{S_}(X, {ua}, {wa}, H, P, geo, inv_m), j, geo)")
    a(f"    db = rate_{S_}(deriv_{S_}(Y, {ub}, {wb}, H, P, geo, inv_m), j, geo)")
    a("    span = sc - s")
    a("    th, slope = S._hermite_root(ga, gb, span * dt * da, span * dt * db)")
    a("    QB = Y")
    a("    a, b = s, sc")
    a("    side = 0")
    a("    cp, gp = s, ga")
    a("    for _it in range(60):")
    a("        if b - a <= S.SWITCH_TOL:")
    a("            break")
    a("        if _it == 0:")
    a("            c = s + th * span")
    a("        elif ga == 0.0:")
    a("            c = a + 0.5 * S.SWITCH_TOL")
    a("        elif _it == 1:")
    a("            c = cp - 2.0 * gp * span / slope")
    a("        else:")
    a("            c = (a * gb - b * ga) / (gb - ga)")
    a("        if not (a < c < b):")
    a("            c = 0.5 * (a + b)")
    a(f"        Q = kinked_{S_}(X, UU, s, c, dt, H, P, geo, inv_m)")
    a(f"        gc = rate_{S_}(Q, j, geo) - zs")
    a("        if gc != 0.0 and (gc > 0.0) == (gb > 0.0):  # past the switch velocity")
    a("            b, gb = c, gc")
    a("            QB = Q")
    a("            if side == 1:")
    a("                ga *= 0.5")
    a("            side = 1")
    a("        else:  # short of it or exactly at it")
    a("            a, ga = c, gc")
    a("            if side == -1:")
    a("                gb *= 0.5")
    a("            side = -1")
    a("        cp, gp = c, gc")
    a("    return b, QB")

    # S._locate_in: a piece with each mode switch located and restarted from
    ms = [f"m{j}" for j in range(nw)]
    es = [f"e{j}" for j in range(nw)]
    held = _tup([f"HOLD_CHARGING if m{j} == L.MODE_CHARGING else HOLD_SHUNT" for j in range(nw)])
    a("\n")
    a(jit)
    a(f"def locate_in_{S_}(X, UU, sa, sc, dt, M0, agree0, whole, P, geo, inv_m):")
    a('    """:func:`~regen_suspension.integrator._locate_in` for this shape: ``(state, fraction reached)``."""')
    a(f"    {', '.join(uu)}, = UU")
    a(f"    U2, W2 = {_tup([f'u2_{j}' for j in range(nw)])}, {_tup([f'w2_{j}' for j in range(nw)])}")
    a("    x = X")
    a("    s = sa")
    a(f"    {', '.join(ms)}, = M0")
    L += [f"    zs{j} = 0.0" for j in range(nw)]
    a("    for _k in range(S.MAX_SWITCHES):")
    a(f"        M = {_tup(ms)}")
    a(f"        H = {held}")
    a("        if _k > 0:")
    a(f"            y, kept = tracked_{S_}(x, UU, s, sc, dt, M, H, NOT_TOP, P, geo, inv_m)")
    a("        elif agree0:  # the held piece is the one located_ ran, whose stages changed regime: its pieces")
    a(f"            y, kept = tracked_{S_}(x, UU, s, sc, dt, M, H, TOP, P, geo, inv_m)")
    a("        else:")
    a(f"            y = kinked_{S_}(x, UU, s, sc, dt, H, P, geo, inv_m)")
    a("            kept = False")
    a(f"        {', '.join(es)}, = modes_{S_}(y, U2, W2, P, geo, inv_m)")
    a("        same = True")
    for j in range(nw):
        a(f"        if e{j} != m{j}:")
        a("            same = False")
        a(f"            zs{j} = S.switch_velocity(rate_{S_}(x, WHEEL[{j}], geo), rate_{S_}(y, WHEEL[{j}], geo), P[{j}])")
    a("        if same:  # no net switch: a kink only (tyre, law branch, Re clamp)")
    a("            if kept:  # the held integration ran with no mode held")
    a("                return y, sc")
    a("            if whole:  # perhaps a band crossed within the rest: located piece by piece")
    a("                return x, s")
    a(f"            return kinked_{S_}(x, UU, s, sc, dt, {none}, P, geo, inv_m), sc")
    a("        best, first = sc, -1")
    a("        qbest = y")
    for j in range(nw):
        a(f"        if e{j} != m{j}:")
        a(f"            za = rate_{S_}(x, WHEEL[{j}], geo)")
        a(f"            zb = rate_{S_}(y, WHEEL[{j}], geo)")
        a(f"            b, qb = crossing_{S_}(x, UU, s, sc, dt, H, WHEEL[{j}], za - zs{j}, zb - zs{j}, zs{j}, y, P, geo,"
          " inv_m)")
        a("            if first < 0 or b < best:")
        a(f"                best, first = b, {j}")
        a("                qbest = qb")
    a("        x = qbest")
    a("        s = best")
    for j in range(nw):
        a(f"        if first == {j}:")
        a(f"            m{j} = e{j}")
    a("        if s >= sc:")
    a("            return x, sc")
    a("    if whole:")
    a("        return x, s")
    a(f"    return kinked_{S_}(x, UU, s, sc, dt, {none}, P, geo, inv_m), sc")

    # S._located_pieces: SUBSTEPS pieces of [s0, 1], the switches located in each
    a("\n")
    a(jit)
    a(f"def located_pieces_{S_}(X, UU, s0, dt, P, geo, inv_m):")
    a('    """:func:`~regen_suspension.integrator._located_pieces` for this shape."""')
    a("    cur = X")
    a("    for m in range(S.SUBSTEPS):")
    a("        sa = s0 + (1.0 - s0) * m / S.SUBSTEPS")
    a("        sc = s0 + (1.0 - s0) * (m + 1.0) / S.SUBSTEPS")
    a(f"        y, changed, agree, M = piece_{S_}(cur, UU, sa, sc, dt, {none}, P, geo, inv_m)")
    a("        if changed:")
    a(f"            y, _s = locate_in_{S_}(cur, UU, sa, sc, dt, M, agree, PART, P, geo, inv_m)")
    a("        cur = y")
    a("    return cur")

    # S._located: the step located whole where a stage changed a mode, else (and for what is left) piece by piece
    a("\n")
    a(jit)
    a(f"def located_{S_}(X, UU, dt, M, agree, P, geo, inv_m):")
    a('    """:func:`~regen_suspension.integrator._located` for this shape, given the step\'s first-stage modes M '
      'and whether every stage chose them (the main loop\'s stages are the step\'s piece)."""')
    a("    if agree or not S._held_smooth(P):")
    a(f"        return located_pieces_{S_}(X, UU, 0.0, dt, P, geo, inv_m)")
    a(f"    y, s = locate_in_{S_}(X, UU, 0.0, 1.0, dt, M, agree, WHOLE, P, geo, inv_m)")
    a("    if s < 1.0:")
    a(f"        return located_pieces_{S_}(y, UU, s, dt, P, geo, inv_m)")
    a("    return y")
    return "\n".join(L) + "\n"


def kernel_source(nb: int, nw: int) -> str:
    """The source of ``run_<nb>_<nw>``: :func:`~regen_suspension.integrator.run_one` for one shape."""
    n = 2 * nb + 3 * nw
    s = [f"s{q}" for q in range(n)]
    t = [f"t{q}" for q in range(n)]
    L = []
    a = L.append
    a("@numba.njit(cache=True, nogil=True, error_model=\"numpy\")")  # a thread per case: regen_suspension.streamed
    a(f"def run_{nb}_{nw}(P, geo, inv_m, nb, dt, n_steps, xo, vo, sine, shifts, y0, rec_start, stride, out, width, y_end):")
    a(f'    """{nb} body coordinate(s) on {nw} wheel(s): the generic kernel\'s loop, one scalar per entry."""')
    a(f"    mdl = (P, geo, inv_m, nb, np.zeros({nw}, np.int64))")
    a(f"    n = {n}")
    a("    ns = 2 * n_steps + 1")
    a("    yarr = np.empty(n)")
    for j in range(nw):
        a(f"    p{j} = P[{j}]")
        for k in range(1, nb):  # geo[j, 0] = 1
            a(f"    g{j}_{k} = geo[{j}, {k}]")
        a(f"    sh{j} = shifts[{j}]")
        a(f"    sn{j} = 0.0")
        a(f"    cs{j} = 1.0")
    for k in range(nb):
        a(f"    im{k} = inv_m[{k}]")
    for q in range(n):
        a(f"    s{q} = y0[{q}]")
    a("    h2 = 0.5 * dt")
    a("    h6 = dt / 6.0")
    a("    amp, om = sine[0], sine[1]")
    a("    analytic = om > 0.0")
    a("    ch, sh = math.cos(om * h2), math.sin(om * h2)")
    a("    r = 0")
    a("    jumps = S._force_can_jump(P)  # a mode switch can make the force jump: located_<shape>")
    a("    for n_ in range(n_steps):")
    a("        jj = 2 * n_")
    a("        if analytic:")
    for j in range(nw):
        a("            if n_ % 256 == 0:")
        a(f"                ang = om * jj * h2 - om * sh{j}")
        a(f"                sn{j}, cs{j} = math.sin(ang), math.cos(ang)")
        a(f"            rs1, rc1 = sn{j} * ch + cs{j} * sh, cs{j} * ch - sn{j} * sh")
        a("            rs2, rc2 = rs1 * ch + rc1 * sh, rc1 * ch - rs1 * sh")
        a(f"            u0_{j}, w0_{j} = -amp * sn{j}, -amp * om * cs{j}")
        a(f"            u1_{j}, w1_{j} = -amp * rs1, -amp * om * rc1")
        a(f"            u2_{j}, w2_{j} = -amp * rs2, -amp * om * rc2")
        a(f"            sn{j}, cs{j} = rs2, rc2")
    a("        else:")
    for j in range(nw):
        a(f"            b = {j} * ns + jj")
        a(f"            u0_{j}, w0_{j}, u1_{j} = xo[b], vo[b], xo[b + 1]")
        a(f"            w1_{j}, u2_{j}, w2_{j} = vo[b + 1], xo[b + 2], vo[b + 2]")
    hot = _hot(nw)
    _ev(L, 8, "a", s, [f"u0_{j}" for j in range(nw)], [f"w0_{j}" for j in range(nw)], nb, nw, True, fn=hot)
    a("        m = n_ - rec_start")
    a("        if m >= 0 and m % stride == 0:")
    a("            o = r * width")
    for k in range(nb):
        a(f"            out[o + {3 * k}] = s{2 * k}")
        a(f"            out[o + {3 * k + 1}] = s{2 * k + 1}")
        a(f"            out[o + {3 * k + 2}] = da{2 * k + 1}")
    for j in range(nw):
        o = 2 * nb + 3 * j
        c = 3 * nb + N_WHEEL_CH * j
        vals = [f"s{o}", f"s{o + 1}", f"da{o + 1}", f"fd{j}", f"tg{j}", f"ft{j}", f"cu{j}", f"rr{j}", f"md{j}",
                f"u0_{j}", f"w0_{j}"]
        for q, v in enumerate(vals):
            a(f"            out[o + {c + q}] = {v}")
    a("            r += 1")
    for q in range(n):
        a(f"        t{q} = s{q} + h2 * da{q}")
    _ev(L, 8, "b", t, [f"u1_{j}" for j in range(nw)], [f"w1_{j}" for j in range(nw)], nb, nw, False, fn=hot,
        mode="mdb_")
    for q in range(n):
        a(f"        t{q} = s{q} + h2 * db{q}")
    _ev(L, 8, "c", t, [f"u1_{j}" for j in range(nw)], [f"w1_{j}" for j in range(nw)], nb, nw, False, fn=hot,
        mode="mdc_")
    for q in range(n):
        a(f"        t{q} = s{q} + dt * dc{q}")
    _ev(L, 8, "e", t, [f"u2_{j}" for j in range(nw)], [f"w2_{j}" for j in range(nw)], nb, nw, False, fn=hot,
        mode="mde_")
    a("        if ra == rb and ra == rc and ra == re:")
    for q in range(n):
        a(f"            s{q} = s{q} + h6 * (da{q} + 2.0 * db{q} + 2.0 * dc{q} + de{q})")
    uu = _tup(_step_inputs(nw))
    a("        elif not jumps:  # the step again in SUBSTEPS pieces, no mode held")
    a(f"            cur = {_tup(s)}")
    a(f"            UU = {uu}")
    a("            for m in range(S.SUBSTEPS):  # S._pieces over the whole step: its fractions with sa = 0, sc = 1")
    a("                qa = 0.0 + (1.0 - 0.0) * m / S.SUBSTEPS")
    a("                qc = 0.0 + (1.0 - 0.0) * (m + 1.0) / S.SUBSTEPS")
    a(f"                cur, _c, _s, _m = piece_{nb}_{nw}(cur, UU, qa, qc, dt, {_tup(['HOLD_NONE'] * nw)}, P, geo, inv_m)")
    a(f"            {', '.join(s)}, = cur")
    a("        else:  # a mode switch can make the force jump: each switch located")
    agree = " and ".join(f"md{g}_{j} == md{j}" for g in "bce" for j in range(nw))
    a(f"            {', '.join(s)}, = located_{nb}_{nw}({_tup(s)}, {uu}, dt, {_tup([f'md{j}' for j in range(nw)])}, "
      f"{agree}, P, geo, inv_m)")
    body = " and ".join(f"abs(s{q}) < S.DIVERGENCE_BOUND" for q in range(2 * nb))
    a(f"        if not ({body}):  # body coordinates and rates; also catches NaN")
    a("            return n_ + 1")
    for j in range(nw):
        o = 2 * nb + 3 * j
        a(f"        if not (abs(s{o}) < S.DIVERGENCE_BOUND and abs(s{o + 1}) < S.DIVERGENCE_BOUND):")
        a("            return n_ + 1")
    a("    m = n_steps - rec_start")
    a("    if m >= 0 and m % stride == 0:")
    for q in range(n):
        a(f"        yarr[{q}] = s{q}")
    a(f"        u, w = np.empty({nw}), np.empty({nw})")
    a(f"        for j in range({nw}):")
    a("            if analytic:")
    a("                ang = om * (n_steps * dt) - om * shifts[j]")
    a("                u[j], w[j] = -amp * math.sin(ang), -amp * om * math.cos(ang)")
    a("            else:")
    a("                u[j], w[j] = xo[j * ns + 2 * n_steps], vo[j * ns + 2 * n_steps]")
    a("        S._record(out[r * width:(r + 1) * width], yarr, u, w, mdl)")
    a(f"    if y_end.size == {n}:")
    for q in range(n):
        a(f"        y_end[{q}] = s{q}")
    a("    return -1")
    return "\n".join(L) + "\n"


def source() -> str:
    parts = [HEADER]
    for nb, nw in SHAPES:
        parts.append("\n\n" + located_source(nb, nw))
        parts.append("\n\n" + kernel_source(nb, nw))
    parts.append("\n\nRUNS = {" + ", ".join(f"({nb}, {nw}): run_{nb}_{nw}" for nb, nw in SHAPES) + "}\n")
    return "".join(parts)


def runs() -> dict:
    """``{(body coordinates, wheels): one case's loop}`` (``run_<nb>_<nw>``, without the GIL), written and imported
    on the first call; :func:`regen_suspension.simulation.run_loops` runs a batch of cases on them, a thread per core."""
    return _module().RUNS


@functools.cache
def _module():
    """The kernels' module, written to the keyed folder and imported (once a process)."""
    path = jit_cache.cache_folder() / "unrolled_kernels.py"
    text = source()
    if not path.is_file() or path.read_text() != text:
        tmp = path.with_name(f".{path.name}.{os.getpid()}")
        tmp.write_text(text)
        os.replace(tmp, path)  # atomic: a process starting beside this one reads no file or all of it
    jit_cache.claim(path)
    spec = importlib.util.spec_from_file_location(MODULE, path)
    module = importlib.util.module_from_spec(spec)
    sys.modules[MODULE] = module
    spec.loader.exec_module(module)
    return module
