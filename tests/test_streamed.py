"""Road cases reduced while they integrate (:mod:`regen_suspension.streamed`) against their recorded runs.

The stream runs the recorded run's own unrolled loop a chunk at a time and folds the records into
the same compiled estimators (:func:`regen_suspension.road_pass.feed`), so every metric but the
weighted ones must equal the recorded run's :func:`~regen_suspension.metrics.road_metrics`; the
weighted ones come from the recursive ISO 2631-1 filters instead of the recorded window's spectrum.
"""
import math
import types

import numpy as np
import pytest

import regen_suspension as rs
from regen_suspension import metrics as M
from regen_suspension import road_pass as RP
from regen_suspension import simulation as S
from regen_suspension import streamed
from test_road_pass import CASES

# The same estimators on the same rows in the same order: only the sums' association can differ (a
# wheel's window is fed 4096 rows at a time; a full car's corner is the body point summed in a loop
# where the recorded corner takes a matrix product). 1e-10 is the recorded pass's own tolerance
# against the channel arrays (tests/test_road_pass.py); a lost or doubled row moves a metric by 1e-5 or more.
RTOL = 1e-10
# The recursive Wk/Wd against the recorded window's spectral weighting: the filter runs from t = 0 and
# has settled by the window (its slowest pole, the 0.4 Hz band limit, decays in 0.56 s; the window
# starts at 2 s), while the spectrum weights the window cut off at both ends. That end effect shrinks
# with the window's length (test_the_weighted_gap_is_the_windows_ends): 1.7 % on a 6.9 s window (the
# half car at 80 km/h on 200 m), 0.17 % on 25 s, 0.06 % on 79 s, 0.15 % at most on the library
# sweep's 58-88 s. The filters' own gain error is below 0.1 % up to 20 Hz
# (test_the_recursive_weighting_has_the_analog_gain). The tolerance is 0.2 s over the window's
# length (2.9 % on 6.9 s); a wrong filter (a missing section) moves the weighted RMS by tens of per cent.
WEIGHTED_END_S = 0.2
WEIGHTED = {"wk_rms_acc_mps2", "seat_wk_rms_mps2", "seat_wd_x_rms_mps2", "seat_wd_y_rms_mps2", "seat_vtv_mps2"}

EXTRA = [
    ("stride 2, from 1 s", dict(road=rs.city_road(length_m=200.0), damper=rs.regenerative(), speed_kmh=60,
                                dt_s=5e-4, record_dt_s=1e-3, record_from_s=1.0)),
]


def _prepare(kw):
    kw = dict(kw)
    return S.prepare_case(kw.pop("road"), kw.pop("damper"), kw.pop("speed_kmh"), **kw)


@pytest.fixture(scope="module")
def pairs():
    labels = [lab for lab, _ in CASES + EXTRA]
    cases = [_prepare(kw) for _, kw in CASES + EXTRA]
    assert all(streamed.streamable(c) for c in cases)
    out = {}
    for energy in (True, False):
        got = streamed.run_metrics(cases, energy=energy)
        runs = S.run_all(cases)
        for lab, g, r in zip(labels, got, runs):
            out[lab, energy] = (g, r.metrics(energy=energy), r)
    return out


@pytest.mark.parametrize("label", [lab for lab, _ in CASES + EXTRA])
def test_a_streamed_case_has_its_recorded_runs_metrics(pairs, label):
    for energy in (True, False):
        got, ref, run = pairs[label, energy]
        assert not isinstance(got, Exception), got
        window_s = run.t[-1] - run.t[0] - 2.0
        assert list(got.index) == list(ref.index)
        for k in ref.index:
            a, b = float(got[k]), float(ref[k])
            if math.isnan(b):
                assert math.isnan(a), (label, k)
            elif k in WEIGHTED:
                assert a == pytest.approx(b, rel=WEIGHTED_END_S / window_s), (label, k, a, b)
            else:
                assert a == pytest.approx(b, rel=RTOL, abs=1e-300), (label, k, a, b)


@pytest.mark.parametrize("label", [lab for lab, _ in CASES + EXTRA])
def test_the_streamed_weighting_is_the_recursive_filter_over_the_recorded_run(pairs, label):
    """The in-kernel filter equals the same filter run over the recorded samples (to round-off)."""
    got, _ref, run = pairs[label, True]
    skip = run._window_index(run.t[0] + 2.0, None)[0]
    if run.wheels == ("",):
        acc = run.cols["as_mps2"]
        assert got["wk_rms_acc_mps2"] == pytest.approx(M.weighted_rms_recursive(acc, run.dt_s, "wk", skip), rel=RTOL)
    else:
        seat = run.seat_acc()
        assert got["seat_wk_rms_mps2"] == pytest.approx(
            M.weighted_rms_recursive(seat["vertical"], run.dt_s, "wk", skip), rel=RTOL)
        assert got["seat_wd_x_rms_mps2"] == pytest.approx(
            M.weighted_rms_recursive(seat["fore_aft"], run.dt_s, "wd", skip), rel=RTOL)


def test_the_weighted_gap_is_the_windows_ends():
    """The recursive and the spectral weighting part by the window's ends: the gap shrinks as it lengthens.

    Were it the filters' gain error (the alternative), it would not depend on the window's length.
    """
    gaps = []
    for length_m in (200.0, 1800.0):
        c = _prepare(dict(road=rs.city_road(length_m=length_m), damper=rs.regenerative("continuous_symmetric"),
                          speed_kmh=80, vehicle=rs.vehicles.thesis_car("half")))
        got, ref = streamed.run_metrics([c])[0], S.run_all([c])[0].metrics()
        gaps.append(abs(got["seat_wd_x_rms_mps2"] / ref["seat_wd_x_rms_mps2"] - 1.0))
    assert gaps[0] > 5e-3  # 1.7 % measured on the 6.9 s window
    assert gaps[1] < gaps[0] / 5.0  # 0.06 % on 79 s: 9 times the length, a gap 27 times smaller


@pytest.mark.parametrize("kind", ["wk", "wd"])
@pytest.mark.parametrize("freq", [0.5, 1.0, 4.0, 8.0, 16.0])
def test_the_recursive_weighting_has_the_analog_gain(kind, freq):
    """A settled sine through the filter keeps amplitude x |W(f)|: the bilinear sections' warping is small."""
    dt = 1e-3
    t = np.arange(int(60.0 / dt)) * dt
    x = np.sin(2 * np.pi * freq * t)
    w = (M.wk_weighting if kind == "wk" else M.wd_weighting)(freq)
    rms = M.weighted_rms_recursive(x, dt, kind, skip=int(20.0 / dt))
    # 0.1 %: the measured gain error is 5e-5 at 10 Hz and 6e-4 at 20 Hz; 40 s of a sine average its square to 1e-4
    assert rms == pytest.approx(w / math.sqrt(2.0), rel=1e-3)


def test_a_bad_weighting_is_refused_by_name():
    with pytest.raises(ValueError, match="kind = 'wx': must be 'wk' or 'wd'"):
        M.weighting_sections("wx", 1e-3)
    with pytest.raises(ValueError, match=r"skip = 10: must be in \[0, 9\], a sample of the 10 given"):
        M.weighted_rms_recursive(np.ones(10), 1e-3, "wk", skip=10)


def test_a_streamed_case_that_fails_keeps_its_error_and_the_others_their_metrics():
    ok = _prepare(dict(road=rs.city_road(length_m=200.0), damper=rs.regenerative(), speed_kmh=50))
    short = _prepare(dict(road=rs.city_road(length_m=200.0), damper=rs.regenerative(), speed_kmh=50, duration_s=2.005))
    got = streamed.run_metrics([ok, short], settle_s=2.0)
    assert got[0]["dlc"] == pytest.approx(S.run_all([ok])[0].metrics()["dlc"], rel=RTOL)
    assert isinstance(got[1], ValueError) and "too short for settle_s = 2" in str(got[1])


def test_a_case_that_cannot_stream_goes_the_recorded_way(monkeypatch):
    assert not streamed.streamable(S.prepare_case(rs.SineRoad(0.01, 2.0), rs.regenerative(), None, 6.0))
    case = _prepare(dict(road=rs.city_road(length_m=200.0), damper=rs.regenerative(), speed_kmh=50))
    assert streamed.streamable(case)
    monkeypatch.setattr(streamed, "streamable", lambda c: False)  # as a sine or a shape with no unrolled loop
    got = streamed.run_metrics([case])[0]
    assert got.equals(S.run_all([case])[0].metrics())  # the recorded run's metrics, spectral Wk included


def test_the_switch_grid_finds_the_recorded_pass_switches():
    """The fixed grid over +-ZD_LIMIT finds the switch velocities the records' own range gives."""
    run = rs.simulate(rs.city_road(length_m=200.0), rs.fixed_re(100.0), 60)
    p = np.ascontiguousarray(run.case.p, float)
    zd = run.cols["zdot_mps"]
    fixed, _on = RP.switch_grid(p, True, -RP.ZD_LIMIT, RP.ZD_LIMIT)
    own = M.mode_transitions(zd.min() - 1e-3, zd.max() + 1e-3, p, 2001)
    assert own.size >= 2  # the run does cross the thresholds
    inside = fixed[(fixed > zd.min() - 1e-3) & (fixed < zd.max() + 1e-3)]
    np.testing.assert_allclose(inside, own, rtol=0, atol=1e-12)  # both bisected to ~1e-13 m/s


def test_a_case_whose_zdot_leaves_the_switch_grid_is_run_recorded():
    # the stream cuts each interval at the mode switches it found once over |Zdot| < ZD_LIMIT (5 m/s); a run
    # beyond that range is flagged and reduced from its records instead. The city road with 100 times its PSD
    # (10 times its heights) at 80 km/h: Zdot reaches about 9 m/s, with the wheel off the road at times
    case = S.prepare_case(rs.city_road(road_factor=100.0, length_m=100.0), rs.regenerative(), 80.0)
    run = S.run_all([case])[0]
    assert np.abs(run.df.vs_mps - run.df.vu_mps).max() > RP.ZD_LIMIT, "the case must leave the switch grid"
    out = [None]
    assert streamed._stream_batch([case], [0], 2.0, True, out) == [0], "flagged, handed back to be run recorded"
    assert out == [None], "and given no streamed metrics"
    got = streamed.run_metrics([case])[0]
    want = run.metrics()
    # the recorded run's own metrics, to the bit: the stream's weighted metrics would differ (its recursive filters)
    assert list(got.index) == list(want.index)
    assert all(g == w or (g != g and w != w) for g, w in zip(got.to_numpy(), want.to_numpy())), (got, want)


def test_a_quarter_car_recorded_into_its_window_has_the_copied_rounds_metrics(monkeypatch):
    """The loop writing straight into the window (RECORD_INTO_WINDOW) changes nothing, to the bit.

    The cases: the fixed-Re damper (located switches), the regenerative damper with a record stride of 2
    whose metrics' window starts inside a round (that round is copied, the later ones written in place), and a
    run shorter than one round."""
    road = rs.city_road(length_m=200.0)
    kws = [dict(road=road, damper=rs.fixed_re(40.0), speed_kmh=40),
           dict(road=road, damper=rs.regenerative(), speed_kmh=60, dt_s=5e-4, record_dt_s=1e-3, record_from_s=1.0),
           dict(road=road, damper=rs.regenerative(), speed_kmh=50, duration_s=2.5)]
    cases = [_prepare(kw) for kw in kws]
    assert cases[1].n_steps > 2 * streamed.CHUNK_STEPS > cases[2].n_steps
    got = streamed.run_metrics(cases)
    monkeypatch.setattr(streamed, "RECORD_INTO_WINDOW", False)
    want = streamed.run_metrics(cases)
    for g, w in zip(got, want):
        assert list(g.index) == list(w.index)
        assert all(a == b or (a != a and b != b) for a, b in zip(g.to_numpy(), w.to_numpy())), (g, w)


def test_cases_on_the_same_inputs_share_them_and_batch_together(monkeypatch):
    """pack_cases keeps one copy of the inputs that cases on the same road, speed and step share; a batch counts
    them once, and a case's results do not depend on whom it shared with."""
    road = rs.city_road(length_m=200.0)
    cases = [_prepare(dict(road=road, damper=d, speed_kmh=v)) for v in (40, 60) for d in
             (rs.fixed_re(40.0), rs.fixed_re(200.0), rs.regenerative())]
    packed = S.pack_cases(cases)
    span, xo_all = packed[7], packed[8]
    one = 2 * cases[0].n_steps + 1
    assert xo_all.size == one + 2 * cases[3].n_steps + 1  # two sets of inputs, not six
    assert (span[:3] == span[0]).all() and (span[3:] == span[3]).all() and span[0, 1] == span[3, 0]
    np.testing.assert_array_equal(xo_all[span[4, 0]:span[4, 1]], cases[4].inputs()[0])
    for c, alone in zip(S.run_all(cases), [S.run_all([c])[0] for c in cases]):
        np.testing.assert_array_equal(c.quarter_records, alone.quarter_records)
    sizes = []
    room = 16.0 * one / 1e6 * 1.5 + 3 * streamed._window_mb(cases[0])  # one set of inputs and 3 windows, not two
    monkeypatch.setattr(streamed, "INPUT_MB", room)
    real = streamed._stream_batch
    monkeypatch.setattr(streamed, "_stream_batch", lambda cs, idx, *a: sizes.append(len(idx)) or real(cs, idx, *a))
    got = streamed.run_metrics(cases)
    assert sizes == [3, 3]  # the three cases at one speed share a batch's one set of inputs
    assert all(not isinstance(g, Exception) for g in got)


def test_a_streams_metrics_do_not_depend_on_its_round_length(monkeypatch):
    """Every sum runs on from the last round's in the rows' order, so rounds of another length give the same
    metrics to the bit; the charging share, a sum over the intervals, is then the recorded pass's exactly."""
    road = rs.city_road(length_m=200.0)
    cases = [_prepare(dict(road=road, damper=rs.fixed_re(40.0), speed_kmh=40)),
             _prepare(dict(road=road, damper=rs.regenerative("continuous_symmetric", "voltage_switched"),
                           speed_kmh=60))]
    got = streamed.run_metrics(cases)
    monkeypatch.setattr(streamed, "CHUNK_STEPS", 1000)  # and not a divisor of the other
    again = streamed.run_metrics(cases)
    for g, a, run in zip(got, again, S.run_all(cases)):
        assert all(x == y or (x != x and y != y) for x, y in zip(g.to_numpy(), a.to_numpy())), (g, a)
        assert 0.0 < g["charging_fraction"] < 1.0
        assert g["charging_fraction"] == run.metrics()["charging_fraction"]


@pytest.mark.parametrize("rec_start, stride, dt_s", [(0, 1, 9e-4), (0, 1, 6e-4), (3, 2, 5e-4), (1000, 1, 1e-3),
                                                      (7, 3, 7.2e-4), (0, 1, 1e-3 / 3)])
def test_the_windows_first_record_is_the_recorded_runs(rec_start, stride, dt_s):
    """streamed._skip finds the record the recorded run's window starts at (a search of every record time), for
    settling times on, next to and between the record times."""
    n_steps = 40000
    case = types.SimpleNamespace(rec_start=rec_start, stride=stride, dt_s=dt_s, n_steps=n_steps,
                                 n_records=(n_steps - rec_start) // stride + 1)
    t = (rec_start + np.arange(case.n_records) * stride) * dt_s
    for settle in [0.0, 2.0, 1.0, 0.5 * dt_s, 2.0 + 0.25 * dt_s, 2.0 - 0.25 * dt_s, 2.0 + stride * dt_s * 0.75,
                   float(t[-1] - t[0]), float(t[-1] - t[0]) + 1.0, 123.0 * stride * dt_s, 1e9]:
        want = int(np.searchsorted(t, t[0] + settle - 0.25 * dt_s))
        assert streamed._skip(case, settle) == want, (settle, want)


def _bits(a, b) -> bool:
    """Two metric Series equal to the bit, index and order included (NaN where the other has NaN)."""
    return list(a.index) == list(b.index) and all(x == y or (x != x and y != y) for x, y in zip(a.to_numpy(),
                                                                                                  b.to_numpy()))


def test_a_quarter_car_with_its_window_kept_has_every_recorded_metric_to_the_bit():
    """spectral_wk=True: the window's body acceleration is kept and weighted as the recorded run's is, so the
    Wk RMS joins every other metric in being the recorded run's to the bit, on every quarter-car case of the
    estimators' own test (each damper and policy, both circuits, the clamp, no charging) and a stride of 2
    whose window starts inside a round. A half or full car keeps nothing (its seat is weighted recursively)."""
    labels = [lab for lab, _ in CASES + EXTRA]
    cases = [_prepare(kw) for _, kw in CASES + EXTRA]
    quarter = [q for q, c in enumerate(cases) if streamed.keeps_acc(c)]
    assert len(quarter) >= 8 and len(quarter) < len(cases)  # the vehicles of CASES are left to the recursive filter
    for energy in (True, False):
        got = streamed.run_metrics([cases[q] for q in quarter], energy=energy, spectral_wk=True)
        for q, g, run in zip(quarter, got, S.run_all([cases[q] for q in quarter])):
            assert not isinstance(g, Exception), (labels[q], g)
            assert _bits(g, run.metrics(energy=energy)), (labels[q], energy, g, run.metrics(energy=energy))
    # the recursive filter's Wk, which the default keeps, is not the spectral one: the kept window is what changed it
    default = streamed.run_metrics([cases[quarter[0]]])[0]
    assert default["wk_rms_acc_mps2"] != got[0]["wk_rms_acc_mps2"]


def test_a_speed_sweep_is_its_recorded_runs_to_the_bit_its_failures_included():
    """speed_sweep reduces its quarter cars as they run (sweeps.road_table): the frame (columns, rows, error
    messages) is the one run_many gives from the recorded runs, and the warning names the failed case."""
    road = rs.city_road(length_m=200.0)
    dampers = ["conventional", rs.fixed_re(40.0), rs.regenerative("continuous_symmetric", "voltage_switched")]
    got = rs.speed_sweep([40.0, 70.0], road, dampers)
    cases = [S.prepare_case(road, rs.dampers.as_damper(d), s, record_dt_s=1e-3) for s in (40.0, 70.0) for d in dampers]
    want = S.run_many(cases, lambda run: M.road_metrics(run, 2.0))
    order = [3 * j + k for k in range(3) for j in range(2)]  # the sweep's rows: damper, then speed
    assert got.reset_index(drop=True).equals(want.iloc[order].reset_index(drop=True))
    # at 50 km/h the 200 m last 14.4 s: a window from 14.39 s is too short; at 20 km/h (36 s) it is not. The
    # failed row keeps the recorded path's message, and the warning points at the sweep's caller
    with pytest.warns(RuntimeWarning, match="1 of 2 cases failed: .*too short for settle_s = 14.39") as w:
        mixed = rs.speed_sweep([20.0, 50.0], road, "continuous_asymmetric", settle_s=14.39)
    assert w[0].filename == __file__
    cases = [S.prepare_case(road, rs.dampers.as_damper("continuous_asymmetric"), s, record_dt_s=1e-3)
             for s in (20.0, 50.0)]
    with pytest.warns(RuntimeWarning):
        want = S.run_many(cases, lambda run: M.road_metrics(run, 14.39))
    assert mixed.reset_index(drop=True).equals(want)
    assert mixed["error"].iloc[0] == "" and mixed["error"].iloc[1].startswith("case 'continuous_asymmetric on ")
