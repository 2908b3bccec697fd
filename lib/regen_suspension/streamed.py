"""Road cases reduced while they integrate: a run's metrics without its records.

A road case that only needs its metrics (a sweep's point, a speed sweep's case) does not need its
time series. :func:`run_metrics` integrates each case of a batch in rounds of :data:`CHUNK_STEPS`
steps on the recorded path's own loop for its shape (each round from the state the last one ended
in, so every state is the recorded run's to the bit), a thread per core taking the cases, and folds
each round's records into the metrics (:func:`regen_suspension.road_pass.absorb` and
:func:`~regen_suspension.road_pass.feed_window`): only a round's records (4096 steps a case) and
each wheel's window of them are ever held, against 112 bytes a step of every case for the whole run.

What it computes, against :func:`~regen_suspension.metrics.road_metrics` of the recorded run
(``tests/test_streamed.py``, every damper, policy, circuit and model):

* every estimator of the compiled pass (moments, peaks, DLC, lift-off, the switch-aware power
  split, the charging share, the located switches): the same code on the same rows, to round-off.
  The controller's switch velocities are found before the run over +-5 m/s of Zdot
  (:func:`~regen_suspension.road_pass.switch_grid`); a run whose Zdot leaves that range is reduced
  from its records instead (none does short of diverging);
* the ISO 2631-1 Wk and Wd weighted RMS through the recursive filter
  (:func:`~regen_suspension.metrics.weighting_sections`), run from the start of the run so that it
  has settled by the window: within 1 % of the recorded window's spectral weighting
  (:func:`~regen_suspension.metrics.weighted_rms`), which the window's two ends set (see the test).
  With ``spectral_wk=True`` a quarter car keeps its window's body acceleration (8 bytes a record, against
  the 112 of its whole record) and weights its spectrum as the recorded run's metrics do: every metric is
  then the recorded run's to the bit (:func:`regen_suspension.sweeps.speed_sweep` runs this way).

Sine cases, and shapes without an unrolled loop, go through the recorded path.
"""
from __future__ import annotations

import math
import types
from concurrent.futures import ThreadPoolExecutor

import numba
import numpy as np
import pandas as pd

from . import jit_cache, unrolled
from . import road_pass as RP
from .metrics import metrics_from_sums, pass_inputs, weighted_rms, weighting_sections
from .roads import SineRoad
from .simulation import SimulationError, divergence_message, ensure_loop, input_key, loop_args, pack_cases, run_all

#: steps integrated between two reductions. Each round costs its Python (three calls' dispatch, the slices):
#: rounds of 4096 against 2048 took 0.89-0.95 of the library sweep's time (three alternating pairs of medians
#: of 5), about 25 us of wall time a round saved. The metrics do not depend on it (every sum runs on from the
#: last round's, tested)
CHUNK_STEPS = 4096
#: road inputs and windows of the cases run at once, MB (a batch's cases share the cores): the recorded path holds
#: 100 MB of records and their inputs at once, so a stream holds no more
INPUT_MB = 100.0
#: a quarter car's loop records straight into its window once the metrics' window has begun (its record row is
#: its corner row); False copies every round's records into the window, as a half or full car's are built
RECORD_INTO_WINDOW = True


def _context(case, j: int):
    """What :func:`~regen_suspension.metrics.metrics_from_sums` reads of wheel j's corner of ``case``."""
    info = case.info
    params = {k: v for k, v in info.items() if not k.startswith("_")}
    if "_dampers" in info:  # a half or full car: the corner's own quarter car and damper
        return types.SimpleNamespace(vehicle=case.model.corners()[j], damper=info["_dampers"][j],
                                     generator=info["_generator"], circuit=info["_circuit"], params=params)
    return types.SimpleNamespace(vehicle=info["_vehicle"], damper=info["_damper"], generator=info["_generator"],
                                 circuit=info["_circuit"], params=params)


def _skip(case, settle_s: float) -> int:
    """Records before the metrics' window: :meth:`~regen_suspension.simulation.Run._window_index`'s search of the
    record times, on the times next to the arithmetic guess only (each time is the same product as the run's
    ``t``; building and searching all of them took 11 ms of the 64-case library sweep's serial part)."""
    n, dt, r0, s = case.n_records, case.dt_s, case.rec_start, case.stride

    def t(r):
        return float(r0 + r * s) * dt

    target = t(0) + settle_s - 0.25 * dt
    r = min(max(math.ceil((target / dt - r0) / s), 0), n) if math.isfinite(target) else n
    while r > 0 and t(r - 1) >= target:  # the first record at or after the target, as searchsorted finds it
        r -= 1
    while r < n and t(r) < target:
        r += 1
    return r


def streamable(case) -> bool:
    """True where :func:`run_metrics` reduces the case while it integrates (a road case of an unrolled shape)."""
    return not isinstance(case.road, SineRoad) and (case.n_body, case.wheel_params.shape[0]) in unrolled.SHAPES


def run_metrics(cases: list, settle_s: float = 2.0, energy: bool = True, spectral_wk: bool = False) -> list:
    """Each case's metrics (as ``run.metrics(settle_s, energy)`` of its recorded run), or the exception it raised.

    The cases run in batches of at most :data:`INPUT_MB` of road inputs and windows (cases on the same
    inputs hold one copy of them), each batch's cases shared among the cores (longest first); a case that cannot
    be streamed, or whose Zdot left the switch grid, is run recorded. ``spectral_wk``: a quarter car's Wk is the
    spectral weighting of its window's body acceleration, kept while it runs (:func:`keeps_acc`), as its recorded
    run's is; False: the recursive filter's, which keeps nothing.
    """
    out: list = [None] * len(cases)
    recorded = []
    todo = []
    for i, c in enumerate(cases):
        (todo if streamable(c) else recorded).append(i)
    batch, size, held = [], 0.0, set()  # a batch's cases on the same inputs share them (pack_cases)
    for i in todo + [None]:
        key = None if i is None else input_key(cases[i])
        mb = 0.0 if i is None else 16.0 * (2 * cases[i].n_steps + 1) * cases[i].wheel_params.shape[0] / 1e6
        win = 0.0 if i is None else _window_mb(cases[i]) + (8.0 * cases[i].n_records / 1e6 if spectral_wk and
                                                            keeps_acc(cases[i]) else 0.0)
        if batch and (i is None or size + win + (mb if key not in held else 0.0) > INPUT_MB):
            recorded += _stream_batch(cases, batch, settle_s, energy, out, spectral_wk)
            batch, size, held = [], 0.0, set()
        if i is not None:
            batch.append(i)
            size += win
            if key not in held:
                held.add(key)
                size += mb
    for i in recorded:
        try:
            out[i] = run_all([cases[i]])[0].metrics(settle_s=settle_s, energy=energy)
        except Exception as exc:  # noqa: BLE001 - the caller records it beside the case
            out[i] = exc
    return out


def keeps_acc(case) -> bool:
    """A quarter car (one body coordinate, one wheel, no vehicle model): its records' column 2 is the body
    acceleration that :func:`~regen_suspension.metrics.road_metrics` weights."""
    return case.model is None and case.n_body == 1 and case.wheel_params.shape[0] == 1


def _window_mb(case) -> float:
    """MB of the windows a streamed case holds (:func:`~regen_suspension.road_pass.streams`), at most a round's rows."""
    rows = RP.CARRY + min(CHUNK_STEPS, case.n_steps) // case.stride + 2
    return 8.0 * 14 * rows * case.wheel_params.shape[0] / 1e6


def _stream_batch(cases, idx: list, settle_s: float, energy: bool, out: list, spectral_wk: bool = False) -> list:
    """Stream the cases ``idx`` (one batch) into ``out``; return those to run recorded instead."""
    chunk = [cases[i] for i in idx]
    skips = np.array([_skip(c, settle_s) for c in chunk], np.int64)
    ok = [q for q, c in enumerate(chunk) if c.n_records - skips[q] >= 16]
    for q in sorted(set(range(len(chunk))) - set(ok)):
        c = chunk[q]
        out[idx[q]] = ValueError(f"run of {c.n_steps * c.dt_s:g} s is too short for settle_s = {settle_s:g} s")
    chunk = [chunk[q] for q in ok]
    idx = [idx[q] for q in ok]
    skips = skips[ok]
    if not chunk:
        return []
    nws = [c.wheel_params.shape[0] for c in chunk]
    consts, zis, filts, seats, ctx = [], [], [], [], []
    for c, nw in zip(chunk, nws):
        cx = [_context(c, j) for j in range(nw)]
        ctx.append(cx)
        for j in range(nw):
            k, z = pass_inputs(cx[j])
            consts.append(k)
        zis.append(z)  # the same for every wheel: it follows from the circuit alone
        dt_rec = c.dt_s * c.stride
        filts.append(np.stack([weighting_sections("wk", dt_rec), weighting_sections("wd", dt_rec)]))
        seat = np.zeros(4)
        if c.model is not None:
            seat[:c.n_body] = c.model.seat_row()
            seat[3] = c.model.seat_h_m
        else:
            seat[0] = 1.0
        seats.append(seat)
    keep = [spectral_wk and keeps_acc(c) for c in chunk]
    status, res, body, wheel_off, accs = _integrate(chunk, skips, np.stack(consts), np.stack(zis), np.stack(filts),
                                                    np.stack(seats), keep)
    again = []
    for q, c in enumerate(chunk):
        if status[q] >= 0:
            out[idx[q]] = SimulationError(divergence_message(c, int(status[q])))
            continue
        nw = nws[q]
        r = np.concatenate([res[wheel_off[q]:wheel_off[q + 1]].ravel(), body[q]])
        if any(r[j * RP.W_SIZE + RP.W_BEYOND] > 0.0 for j in range(nw)):
            again.append(idx[q])
            continue
        try:
            wk = None if accs[q] is None else weighted_rms(accs[q], c.dt_s * c.stride)  # as road_metrics weights it
            out[idx[q]] = _metrics(c, r, nw, ctx[q], energy, wk)
        except Exception as exc:  # noqa: BLE001 - the caller records it beside the case
            out[idx[q]] = exc
    return again


def _integrate(chunk, skips, consts, zis, filts, seats, keep=None):
    """Integrate the cases ``chunk``, each :data:`CHUNK_STEPS` steps a round with every round's records folded
    into its streams. Returns ``(status, res, body, wheel_off, accs)``: the step each case diverged at (-1:
    none), each wheel's output (``W_*``), each case's body sums (``B_*``), and the body acceleration of the
    window (record column 2, from record ``skips[c]`` on) of each case whose ``keep[c]``, else None.

    A thread per core takes the cases one at a time, longest first, and runs each to its end: a
    round is the shape's loop (``run_<nb>_<nw>``, :func:`~regen_suspension.unrolled.runs`) from the
    state the last round left in ``y0_all``, then :func:`~regen_suspension.road_pass.absorb` (the
    weighting filters and each wheel's window) and :func:`~regen_suspension.road_pass.feed_window`
    for each wheel (as final in the case's last round), all three without the GIL. A quarter car's
    loop records straight into its window (:data:`RECORD_INTO_WINDOW`), so absorb only runs its
    filter there; every other round's records are copied in. The threads never
    wait for each other. Rounds in lockstep over the batch, each a parallel kernel and then the
    reduction, lost much more to a process beside them (the 64-case city grid with one core kept
    busy: 1.39 of the recorded path's time in lockstep, one run each; 1.20 in this form, and 1.10
    with both cores free, farm-bench medians of 4-6 alternating runs). The loops and the pass are
    the compiled code a recorded run loads (:func:`~regen_suspension.simulation.run_loops` runs the
    same loops, a case a call); the stream adds :func:`~regen_suspension.road_pass.absorb`.
    """
    packed = pack_cases(chunk)
    (params, geos, inv_ms, nbs, wheel_off, dts, nst, road_span, xo_all, vo_all, sines, y0_all, y_off, rec, strides,
     widths) = packed
    n = len(chunk)
    nws = np.diff(wheel_off)
    cap = np.minimum(CHUNK_STEPS, nst) // strides + 2  # records a round writes at most: its steps', and the run's last
    streams = RP.streams(n, int(wheel_off[-1]), int(cap.max()))
    wbuf, wst, ints, zf, body = streams
    runs = unrolled.runs()

    def args(c):  # case c's loop and its fixed arguments (simulation.loop_args)
        p, geo, inv_m, nb, dt, _, _, _, _, shifts, y = loop_args(packed, c, None)[:11]
        return runs[(int(nb), p.shape[0])], p, geo, inv_m, nb, dt, shifts, y

    for q in {(c.n_body, c.wheel_params.shape[0]): q for q, c in enumerate(chunk)}.values():  # compiled or loaded
        ensure_loop(args(q)[0], loop_args(packed, q, np.empty(0)))  # under the keyed folder's lock; no step is taken
        w = int(widths[q])
        jit_cache.ensure_compiled(RP.absorb, np.empty((0, w)), 0, skips[q], 0, wheel_off[q], wheel_off[q], nbs[q], geos,
                                  seats[q], filts[q], *streams, False)
    RP.compile_feed(wbuf[0], consts[0], zis[0], params[0])

    def one(c):
        run, p, geo, inv_m, nb, dt, shifts, y = args(c)
        wa, wb = int(wheel_off[c]), int(wheel_off[c + 1])
        nw, s, width, r0, n_steps, sine = wb - wa, int(strides[c]), int(widths[c]), int(rec[c]), int(nst[c]), sines[c]
        ns = 2 * n_steps + 1
        xs, vs = xo_all[road_span[c, 0]:road_span[c, 1]], vo_all[road_span[c, 0]:road_span[c, 1]]
        if nw > 1:  # a round's inputs, wheel after wheel (one wheel's are a slice of its run's)
            xo, vo = np.empty(nw * (2 * CHUNK_STEPS + 1)), np.empty(nw * (2 * CHUNK_STEPS + 1))
        out = np.empty(int(cap[c]) * width)
        grids = [RP.switch_grid(params[i], bool(consts[i, RP.C_ELECTRICAL] > 0.0 and consts[i, RP.C_CHARGING] > 0.0),
                                -RP.ZD_LIMIT, RP.ZD_LIMIT) for i in range(wa, wb)]  # each wheel's, on its thread
        own_row = RECORD_INTO_WINDOW and nw == 1 and nb == 1 and geos[wa, 0] == 1.0  # its record row is its window row
        acc = accs[c]
        done = 0
        while done < n_steps:
            k = min(CHUNK_STEPS, n_steps - done)
            d = done - r0
            rs = -d if d <= 0 else (s - d % s) % s  # the round's first recorded step
            mk = 2 * k + 1  # each wheel's inputs of the round, on the half-step grid
            if nw == 1:
                x, v = xs[2 * done:2 * done + mk], vs[2 * done:2 * done + mk]
            else:
                for j in range(nw):
                    xo[j * mk:(j + 1) * mk] = xs[j * ns + 2 * done:j * ns + 2 * done + mk]
                    vo[j * mk:(j + 1) * mk] = vs[j * ns + 2 * done:j * ns + 2 * done + mk]
                x, v = xo[:nw * mk], vo[:nw * mk]
            rec0 = (done + rs - r0) // s  # the round's first record
            direct = own_row and rec0 >= skips[c]  # recorded straight into the window (absorb)
            n0 = int(ints[wa, 0])
            dst = wbuf[wa, n0:].reshape(-1) if direct else out
            st = run(p, geo, inv_m, nb, dt, k, x, v, sine, shifts, y, rs, s, dst, width, y)
            if st >= 0:
                return done + st
            final = done + k == n_steps
            m = (k - 1 - rs) // s + 1 if rs < k else 0
            m += final and k >= rs and (k - rs) % s == 0  # the run's last state, recorded
            if m:
                rows = wbuf[wa, n0:n0 + m] if direct else out[:m * width].reshape(m, width)
                if acc is not None and rec0 + m > skips[c]:  # the window's body acceleration, before absorb moves it
                    lo = max(int(skips[c]) - rec0, 0)
                    acc[rec0 + lo - skips[c]:rec0 + m - skips[c]] = rows[lo:, 2]
                RP.absorb(rows, rec0, skips[c], c, wa, wb, nb, geos, seats[c], filts[c], wbuf, wst, ints, zf, body,
                          direct)
            for i in range(wa, wb):
                RP.feed_window(i, final, wbuf, wst, ints, consts[i], zis[c], params[i], *grids[i - wa])
            done += k
        return -1

    order = np.argsort(-(nst * nws), kind="stable")
    status = np.full(n, -1, np.int64)
    accs = [np.full(int(chunk[c].n_records - skips[c]), np.nan) if keep is not None and keep[c] else None
            for c in range(n)]
    with ThreadPoolExecutor(max(1, numba.get_num_threads())) as pool:
        for c, st in zip(order, pool.map(one, order)):
            status[c] = st
    res = np.zeros((int(wheel_off[-1]), RP.W_SIZE))
    for i in range(int(wheel_off[-1])):
        res[i, :RP.N_RESULTS] = RP.finish(wst[i], wbuf[i, max(int(ints[i, 0]) - 1, 0)], consts[i])
        res[i, RP.W_WK2] = wst[i, RP.T_WK2]
        res[i, RP.W_BEYOND] = wst[i, RP.T_BEYOND]
    for c in range(n):  # every record of the window kept: a gap would be a NaN in it
        if accs[c] is not None and status[c] < 0 and not np.isfinite(accs[c]).all():
            raise AssertionError(f"case {c}: {int(np.isnan(accs[c]).sum())} of its window's accelerations were not kept")
    return status, res, body, wheel_off, accs


def _metrics(case, r, nw: int, ctx: list, energy: bool, wk: float | None = None) -> pd.Series:
    """A streamed case's metrics from its output vector (``road_pass.W_*`` per wheel, then ``B_*``); ``wk``: a
    quarter car's Wk RMS weighted otherwise (None: the recursive filter's)."""
    corners = []
    for j in range(nw):
        w = r[j * RP.W_SIZE:(j + 1) * RP.W_SIZE]
        n = w[RP.R_N]
        corners.append(metrics_from_sums(w[:RP.N_RESULTS], math.sqrt(w[RP.W_WK2] / n) if wk is None else wk, ctx[j],
                                         energy))
    if case.model is None:
        return corners[0]
    from .vehicles import vehicle_metrics

    b = r[nw * RP.W_SIZE:]
    n = b[RP.B_N]

    def std(s1, s2):
        return math.sqrt(max(s2 / n - (s1 / n) ** 2, 0.0))

    body = {"rms": [std(b[RP.B_ACC1 + k], b[RP.B_ACC2 + k]) for k in range(case.n_body)],
            "seat_rms": std(b[RP.B_SEAT1], b[RP.B_SEAT2]), "seat_wk": math.sqrt(b[RP.B_WK2] / n),
            "seat_wd_x": math.sqrt(b[RP.B_WDX2] / n),
            "seat_wd_y": math.sqrt(b[RP.B_WDY2] / n) if case.n_body > 2 else 0.0}
    return vehicle_metrics(case.model, body, corners, energy)


__all__ = ["keeps_acc", "run_metrics", "streamable"]
