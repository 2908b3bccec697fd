"""Road cases reduced while they integrate: a run's metrics without its records.

A road case that only needs its metrics (a sweep's point, a speed sweep's case) does not need its
time series. :func:`run_metrics` integrates a batch of cases in rounds of :data:`CHUNK_STEPS` steps
on the recorded path's own batch kernel (each case from the state the last round ended in, so every
state is the recorded run's to the bit), and folds each round's records into the metrics
(:func:`regen_suspension.road_pass.absorb_batch` and :func:`~regen_suspension.road_pass.feed_window`, the
cases shared among the cores): only a round's records (2048 steps a case) and each wheel's window
of them are ever held, against 112 bytes a step of every case for the whole run.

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
from .integrator import balance
from .metrics import metrics_from_sums, pass_inputs, weighting_sections
from .roads import SineRoad
from .simulation import SimulationError, divergence_message, pack_cases, run_all, run_by_shape

CHUNK_STEPS = 2048  #: steps integrated between two reductions
#: road inputs of the cases run at once, MB (a batch's cases share the cores): the recorded path holds 100 MB of
#: records and their inputs at once, so a stream holds no more
INPUT_MB = 100.0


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
    """Records before the metrics' window (as :meth:`~regen_suspension.simulation.Run._window_index`)."""
    t = (case.rec_start + np.arange(case.n_records) * case.stride) * case.dt_s
    return int(np.searchsorted(t, t[0] + settle_s - 0.25 * case.dt_s))


def streamable(case) -> bool:
    """True where :func:`run_metrics` reduces the case while it integrates (a road case of an unrolled shape)."""
    return not isinstance(case.road, SineRoad) and (case.n_body, case.wheel_params.shape[0]) in unrolled.SHAPES


def run_metrics(cases: list, settle_s: float = 2.0, energy: bool = True) -> list:
    """Each case's metrics (as ``run.metrics(settle_s, energy)`` of its recorded run), or the exception it raised.

    The cases run in batches of at most :data:`INPUT_MB` of road inputs, each batch's cases shared
    among the cores (longest first); a case that cannot be streamed, or whose Zdot left the switch
    grid, is run recorded.
    """
    out: list = [None] * len(cases)
    recorded = []
    todo = []
    for i, c in enumerate(cases):
        (todo if streamable(c) else recorded).append(i)
    batch, size = [], 0.0
    for i in todo + [None]:
        mb = 0.0 if i is None else 16.0 * (2 * cases[i].n_steps + 1) * cases[i].wheel_params.shape[0] / 1e6
        if batch and (i is None or size + mb > INPUT_MB):
            recorded += _stream_batch(cases, batch, settle_s, energy, out)
            batch, size = [], 0.0
        if i is not None:
            batch.append(i)
            size += mb
    for i in recorded:
        try:
            out[i] = run_all([cases[i]])[0].metrics(settle_s=settle_s, energy=energy)
        except Exception as exc:  # noqa: BLE001 - the caller records it beside the case
            out[i] = exc
    return out


def _stream_batch(cases, idx: list, settle_s: float, energy: bool, out: list) -> list:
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
    consts, zis, zs, on, filts, seats, ctx = [], [], [], [], [], [], []
    for c, nw in zip(chunk, nws):
        cx = [_context(c, j) for j in range(nw)]
        ctx.append(cx)
        for j in range(nw):
            k, z = pass_inputs(cx[j])
            consts.append(k)
            p = np.ascontiguousarray(c.wheel_params[j], float)
            g = RP.switch_grid(p, bool(k[RP.C_ELECTRICAL] > 0.0 and k[RP.C_CHARGING] > 0.0), -RP.ZD_LIMIT, RP.ZD_LIMIT)
            zs.append(g[0])
            on.append(g[1])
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
    zs_offs = np.zeros(len(zs) + 1, np.int64)
    zs_offs[1:] = np.cumsum([z.size for z in zs])
    zs_all = np.concatenate(zs) if zs_offs[-1] else np.empty(0)
    on_all = np.concatenate(on)
    status, res, body, wheel_off = _integrate(chunk, skips, np.stack(consts), np.stack(zis), zs_all, on_all, zs_offs,
                                              np.stack(filts), np.stack(seats))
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
            out[idx[q]] = _metrics(c, r, nw, ctx[q], energy)
        except Exception as exc:  # noqa: BLE001 - the caller records it beside the case
            out[idx[q]] = exc
    return again


def _integrate(chunk, skips, consts, zis, zs_all, on_all, zs_offs, filts, seats):
    """Integrate the cases ``chunk`` :data:`CHUNK_STEPS` steps a round, every round's records folded into their
    streams. Returns ``(status, res, body, wheel_off)``: the step each case diverged at (-1: none), each
    wheel's output (``W_*``) and each case's body sums (``B_*``).

    A round is the recorded path's batch kernel on every case still running, each from the state the
    last round left in ``y0_all``, then, on as many threads as numba has, each taking its share of the
    cases: :func:`~regen_suspension.road_pass.absorb_batch` (the weighting filters and each wheel's
    window, without the GIL) and :func:`~regen_suspension.road_pass.feed_window` for each of their
    wheels (a case's last round feeds it as final). So the stream compiles one small kernel beyond
    what a recorded run compiles: measured cold on a short quarter-car case, 3.6 s after the
    recorded run's 45 s, where a parallel reduction that called the pass from compiled code took
    22.4 s on the same day (it linked its own copies of :func:`~regen_suspension.road_pass.feed`), and
    a second copy of each unrolled loop, the first version, 20 s on a faster one. The sweep's speed
    is unchanged (64 city cases, six alternating runs: 0.99 of the parallel reduction's wall time).
    """
    (params, geos, inv_ms, nbs, wheel_off, dts, nst, road_off, xo_all, vo_all, sines, y0_all, y_off, rec, strides,
     widths) = pack_cases(chunk)
    n = len(chunk)
    nws = np.diff(wheel_off)
    cap = CHUNK_STEPS // strides + 2  # records a round writes at most: its steps', and the run's last
    streams = RP.streams(n, int(wheel_off[-1]), int(cap.max()))
    wbuf, wst, ints = streams[:3]
    out_off = np.zeros(n + 1, np.int64)
    out_off[1:] = np.cumsum(cap * widths)
    out = np.empty(out_off[-1])
    status = np.full(n, -1, np.int64)
    done = np.zeros(n, np.int64)  # steps integrated
    kernels = unrolled.batches()
    n_threads = max(1, numba.get_num_threads())

    def reduce(cases, nrows, rec0, final):
        RP.absorb_batch(cases, out, out_off, widths, nrows, rec0, skips, nbs, geos, wheel_off, seats, filts, *streams)
        for c in cases:
            for i in range(wheel_off[c], wheel_off[c + 1]):  # each wheel's switch velocities, and one more mode
                RP.feed_window(i, bool(final[c]), wbuf, wst, ints, consts[i], zis[c], params[i],
                               zs_all[zs_offs[i]:zs_offs[i + 1]], on_all[zs_offs[i] + i:zs_offs[i + 1] + i + 1])

    with ThreadPoolExecutor(n_threads) as pool:
        while True:
            live = (done < nst) & (status < 0)
            if not live.any():
                break
            k = np.where(live, np.minimum(CHUNK_STEPS, nst - done), 0)
            d = done - rec
            rs = np.where(d <= 0, -d, (strides - d % strides) % strides)  # the first recorded step of the round
            rs = np.where(live, rs, 1)  # a case not running records nothing (and reads no input)
            m = nws * np.where(live, 2 * k + 1, 0)  # each wheel's inputs of the round, on the half-step grid
            r_off = np.zeros(n + 1, np.int64)
            r_off[1:] = np.cumsum(m)
            xo, vo = np.empty(r_off[-1]), np.empty(r_off[-1])
            for c in np.nonzero(live)[0]:
                ns, mk = 2 * nst[c] + 1, 2 * k[c] + 1
                for j in range(nws[c]):
                    src = road_off[c] + j * ns + 2 * done[c]
                    dst = r_off[c] + j * mk
                    xo[dst:dst + mk], vo[dst:dst + mk] = xo_all[src:src + mk], vo_all[src:src + mk]
            st = np.full(n, -1, np.int64)
            run_by_shape(chunk, kernels, None, (params, geos, inv_ms, nbs, wheel_off, dts, k, r_off, xo, vo, sines,
                                                y0_all, y_off, rs, strides, widths, out_off, out, st))
            status = np.where(live & (st >= 0), done + st, status)
            final = done + k == nst
            nrows = np.where(rs < k, (k - 1 - rs) // strides + 1, 0)
            nrows += final & (k >= rs) & ((k - rs) % strides == 0)  # the run's last state, recorded
            nrows = np.where(live & (st < 0), nrows, 0)
            rec0 = (done + rs - rec) // strides
            fed = np.nonzero((nrows > 0) | (final & live & (st < 0)))[0]  # a last round feeds as final, rows or none
            jit_cache.ensure_compiled(RP.absorb_batch, fed[:0], out, out_off, widths, nrows, rec0, skips, nbs, geos,
                                      wheel_off, seats, filts, *streams)
            order, bounds = balance(nrows[fed] * nws[fed], n_threads)
            parts = [fed[order[bounds[w]:bounds[w + 1]]] for w in range(bounds.size - 1)]
            for f in [pool.submit(reduce, part, nrows, rec0, final) for part in parts]:
                f.result()
            done = done + k
    res = np.zeros((int(wheel_off[-1]), RP.W_SIZE))
    for c in range(n):
        for i in range(wheel_off[c], wheel_off[c + 1]):
            res[i, :RP.N_RESULTS] = RP.finish(wst[i], wbuf[i, max(int(ints[i, 0]) - 1, 0)], consts[i])
            res[i, RP.W_WK2] = wst[i, RP.T_WK2]
            res[i, RP.W_BEYOND] = wst[i, RP.T_BEYOND]
    return status, res, streams[4], wheel_off


def _metrics(case, r, nw: int, ctx: list, energy: bool) -> pd.Series:
    """A streamed case's metrics from its output vector (``road_pass.W_*`` per wheel, then ``B_*``)."""
    corners = []
    for j in range(nw):
        w = r[j * RP.W_SIZE:(j + 1) * RP.W_SIZE]
        n = w[RP.R_N]
        corners.append(metrics_from_sums(w[:RP.N_RESULTS], math.sqrt(w[RP.W_WK2] / n), ctx[j], energy))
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


__all__ = ["run_metrics", "streamable"]
