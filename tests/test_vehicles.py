"""Half car and full car against physics that cannot lie: decoupling, linear response, energy."""
import math
import sys
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

import regen_suspension as rs
from regen_suspension import linear_model as LM
from regen_suspension import vehicles as V
from regen_suspension.roads import RandomRoad
from regen_suspension.simulation import run_cases
from regen_suspension.tracks import COHERENCE_MODELS, RightTrack, TrackPair, coherence_ratio, read_track_pair_csv


def _corner_columns(run, wheel):
    c = run.corner(wheel).cols
    return np.column_stack([c["xs_m"], c["vs_mps"], c["xu_m"], c["vu_mps"], c["tyre_n"]])


def _quarter_columns(run):
    c = run.cols
    return np.column_stack([c["xs_m"], c["vs_mps"], c["xu_m"], c["vu_mps"], c["tyre_n"]])


def _assert_round_off(a, b):
    # the two runs evaluate the same equations in a different order (the body coordinates, then the
    # corner points): a stable linear system keeps that round-off near 1e-15 of each channel's scale
    scale = np.max(np.abs(b), axis=0)
    assert np.all(np.max(np.abs(a - b), axis=0) <= 1e-9 * scale)


def test_half_car_with_dynamic_index_one_is_two_quarter_cars(city):
    model = V.thesis_car("half")
    model = replace(model, pitch_inertia_kgm2=model.body_mass_kg * model.a_m * model.b_m)
    assert model.dynamic_index == pytest.approx(1.0, rel=1e-15)
    damper = rs.linear(1200.0)
    run = rs.simulate(city, damper, 50.0, 8.0, vehicle=model)
    dt = run.case.dt_s
    front, rear = model.corners()
    q_front = rs.simulate(city, damper, 50.0, 8.0, vehicle=front, dt_s=dt)
    q_rear = rs.simulate(city.with_(shift_m=model.wheelbase_m), damper, 50.0, 8.0, vehicle=rear, dt_s=dt)
    assert q_front.case.dt_s == dt and q_front.t.size == run.t.size
    _assert_round_off(_corner_columns(run, "f"), _quarter_columns(q_front))
    _assert_round_off(_corner_columns(run, "r"), _quarter_columns(q_rear))
    # and the coupling is real: away from index 1 the front differs from its quarter car
    other = rs.simulate(city, damper, 50.0, 8.0, vehicle=replace(model, pitch_inertia_kgm2=0.7 * model.pitch_inertia_kgm2))
    diff = np.max(np.abs(_corner_columns(other, "f")[:, 0] - _quarter_columns(q_front)[:, 0]))
    assert diff > 1e-3 * np.max(np.abs(_quarter_columns(q_front)[:, 0]))


def test_full_car_on_identical_tracks_with_dynamic_index_one_is_four_quarter_cars(city):
    model = V.thesis_car("full")
    model = replace(model, pitch_inertia_kgm2=model.body_mass_kg * model.a_m * model.b_m)
    damper = rs.linear(1200.0)
    run = rs.simulate(city, damper, 40.0, 6.0, coherence="identical", vehicle=model)
    dt = run.case.dt_s
    corners = dict(zip(model.wheels, model.corners()))
    for w in model.wheels:
        road = city if w.startswith("f") else city.with_(shift_m=model.wheelbase_m)
        q = rs.simulate(road, damper, 40.0, 6.0, vehicle=corners[w], dt_s=dt)
        _assert_round_off(_corner_columns(run, w), _quarter_columns(q))


def test_full_car_with_roll_index_one_splits_left_and_right():
    # a = b and I_x = M (t/2)^2; a sine whose period divides the wheelbase delay (front = rear) in
    # anti-phase left/right: each corner is a quarter car of mass M/4, the right side the negative
    model = V.thesis_car("full", a_m=1.3, b_m=1.3)
    model = replace(model, roll_inertia_kgm2=model.body_mass_kg * (model.track_m / 2) ** 2)
    assert model.roll_index == pytest.approx(1.0, rel=1e-15)
    f_hz = 1.5
    speed_kmh = model.wheelbase_m * f_hz * 3.6  # delay L/v = one period
    sine = rs.SineRoad(0.01, f_hz)
    damper = rs.linear(1200.0)
    run = rs.simulate(sine, damper, speed_kmh, 6.0, right_phase_rad=math.pi, vehicle=model)
    q = rs.simulate(sine, damper, None, 6.0, vehicle=model.corners()[0], dt_s=run.case.dt_s)
    ref = _quarter_columns(q)
    _assert_round_off(_corner_columns(run, "fl"), ref)
    _assert_round_off(_corner_columns(run, "rl"), ref)
    right = _corner_columns(run, "fr")
    w = model.corners()[0].static_tyre_load_n
    mirrored = np.column_stack([-ref[:, :4], 2 * w - ref[:, 4]])
    _assert_round_off(right, mirrored)
    assert np.max(np.abs(run.df["pitch_rad"])) < 1e-12 * np.max(np.abs(run.df["roll_rad"]))


def _steady_amplitude(t, y, f_hz, periods):
    """Complex amplitude Y of y = Re(Y e^{i w t}) by least squares over the last ``periods`` periods."""
    keep = t >= t[-1] - periods / f_hz
    w = 2 * math.pi * f_hz
    a = np.column_stack([np.cos(w * t[keep]), np.sin(w * t[keep]), np.ones(keep.sum())])
    (c, s, _), *_ = np.linalg.lstsq(a, y[keep], rcond=None)
    return c - 1j * s


@pytest.mark.parametrize("kind,left_right", [("half", "in_phase"), ("full", "in_phase"), ("full", "anti_phase")])
def test_linear_response_matches_state_space_with_wheelbase_filter(kind, left_right):
    model = V.thesis_car(kind)
    c = 1300.0
    speed_kmh = 60.0
    freqs = np.array([0.5, 1.0, 1.4, 2.5, 5.0, 9.0, 12.0, 15.0])
    amp = 0.002  # small enough that no tyre leaves the road at wheel hop
    cases = [rs.simulation.prepare_case(rs.SineRoad(amp, f), rs.linear(c), speed_kmh, 12.0 + 4.0 / f, right_phase_rad=math.pi if left_right == "anti_phase" else 0.0, vehicle=model) for f in freqs]
    _, ref = LM.frequency_response(model, c, freqs, speed_kmh, left_right)
    nb, nw = model.n_body, len(model.wheels)
    for (idx, rec, status), f, xref in zip(run_cases(cases), freqs, ref):
        assert status == -1
        run = V.VehicleRun(cases[idx], rec)
        assert run.metrics(settle_s=1.0)["max_liftoff_fraction"] == 0.0
        sim = [run.body("disp")[:, k] for k in range(nb)] + [run.corner(w).cols["xu_m"] for w in model.wheels]
        lin = np.concatenate([xref[0:2 * nb:2], xref[2 * nb::2]]) * (1j * amp)  # xo = -amp sin = Re(i amp e^{iwt})
        big = np.abs(lin) > 1e-3 * np.abs(lin).max()  # coordinates the input excites (not roll in phase)
        got = np.array([_steady_amplitude(run.t, y, f, 4) for y in sim])
        # 0.5 %: the bound; RK4 at >= 10 steps per period is far inside it (measured below 1e-5)
        assert np.all(np.abs(got[big] - lin[big]) <= 5e-3 * np.abs(lin[big])), (f, got, lin)
        assert np.all(np.abs(got[~big]) <= 1e-6 * np.abs(lin).max())


def test_wheelbase_filter_is_what_the_rear_sees():
    # a = b and dynamic index 1: at the speed where the rear lags by half a period, front and rear
    # inputs are opposite and the bounce of the centre of mass is exactly zero; at a whole period
    # they are equal and pitch is zero
    model = V.thesis_car("half", a_m=1.3, b_m=1.3)
    model = replace(model, pitch_inertia_kgm2=model.body_mass_kg * model.a_m * model.b_m)
    f = 1.2
    half_period = model.wheelbase_m / (0.5 / f) * 3.6
    whole_period = model.wheelbase_m / (1.0 / f) * 3.6
    _, x_half = LM.frequency_response(model, 1300.0, [f], half_period)
    _, x_whole = LM.frequency_response(model, 1300.0, [f], whole_period)
    assert abs(x_half[0, 0]) < 1e-12 * abs(x_whole[0, 0])
    assert abs(x_whole[0, 2]) < 1e-12 * abs(x_half[0, 2])
    run = rs.simulate(rs.SineRoad(0.002, f), rs.linear(1300.0), half_period, 16.0, vehicle=model)
    bounce = _steady_amplitude(run.t, run.body("disp")[:, 0], f, 4)
    pitch = _steady_amplitude(run.t, run.body("disp")[:, 1], f, 4)
    assert abs(pitch) == pytest.approx(abs(x_half[0, 2]) * 0.002, rel=5e-3)  # the 0.5 %
    assert abs(bounce) < 1e-9 * abs(pitch) * model.a_m  # round-off of the two opposite inputs


@pytest.mark.parametrize("kind", ["quarter", "half", "full"])
def test_energy_balance_every_model(city, kind):
    damper = rs.regenerative("continuous_asymmetric")
    if kind == "quarter":
        from regen_suspension.metrics import energy_balance

        b = energy_balance(rs.simulate(city, damper, 50.0, 20.0))
    else:
        run = rs.simulate(city, damper, 50.0, 20.0, vehicle=V.thesis_car(kind))
        assert run.metrics()["max_liftoff_fraction"] == 0.0
        b = run.energy_balance()
    lost = b["damper_j"] + b["tyre_damping_j"] + b["stored_change_j"]
    assert b["road_work_j"] > 0
    # 1 %: the bound; trapezoidal integrals on the 1 kHz record are far inside it
    assert lost == pytest.approx(b["road_work_j"], rel=1e-2)


def test_step_halving_changes_no_metric_by_more_than_a_tenth_of_a_percent(city):
    model = V.thesis_car("full")
    damper = rs.regenerative("continuous_symmetric")
    coarse = rs.simulate(city, damper, 50.0, 12.0, vehicle=model)
    # the fine run recorded on the coarse run's grid, so the metrics see the same sample times and the
    # difference is the integrator's (the FFT of a record sampled twice as fast weighs its ends
    # differently: 0.12 % on the Wd lateral RMS of this 10 s window)
    fine = rs.simulate(city, damper, 50.0, 12.0, dt_s=coarse.case.dt_s / 2, record_dt_s=coarse.case.dt_s, vehicle=model)
    assert np.array_equal(fine.t, coarse.t)
    a, b = coarse.metrics(), fine.metrics()
    for k in a.index:
        if "liftoff" in k:
            assert a[k] == b[k] == 0.0
            continue
        assert a[k] == pytest.approx(b[k], rel=1e-3), k


def test_right_tracks_share_their_turns_and_each_is_computed_afresh_to_the_bit():
    # the turns arccos(rho_k) are kept per PSD, track and coherence (tracks._shared_turns), not per right track:
    # each seed's and shift's coefficients must be its own computation (the ratio found now) to the bit, and
    # another track width or coherence model must get turns of its own
    from regen_suspension import tracks

    road = rs.city_road(length_m=600.0)  # the two-slope stand-in: its isotropic ratio is the integral per bin
    for seed, shift in ((3, 0.0), (11, 2.7)):
        right = RightTrack.beside(road.with_(seed=seed), 1.5, "isotropic").with_(shift_m=shift)
        left = RandomRoad._unshifted_coefficients(right)
        n = np.arange(left.size) / right.length_m
        turn = rs.roads.libm(math.acos, np.clip(coherence_ratio(right, n, 1.5, "isotropic"), -1.0, 1.0))
        sign = np.where(np.random.default_rng([seed, 1]).random(left.size) < 0.5, -1.0, 1.0)
        assert np.array_equal(right._unshifted_coefficients(), left * np.exp(1j * sign * turn))
        assert tracks._shared_turns(right._seedless()) is tracks._shared_turns(
            RightTrack.beside(road, 1.5, "isotropic")._seedless()), "one PSD and track: one set of turns"
    base = tracks._shared_turns(RightTrack.beside(road, 1.5, "isotropic")._seedless())
    for other in (RightTrack.beside(road, 1.8, "isotropic"), RightTrack.beside(road, 1.5, "ammon"),
                  RightTrack.beside(road.scaled(8.0), 1.5, "ammon")):
        assert not np.array_equal(tracks._shared_turns(other._seedless()), base), other


@pytest.mark.parametrize("model,two_slope", [("isotropic", False), ("isotropic", True), ("ammon", False),
                                             ("ammon:major_road_concrete", False)])
def test_right_track_has_the_left_psd_and_the_target_coherence(model, two_slope):
    # two_slope: the city stand-in's slopes and break, whose isotropic coherence mixes both slopes
    fit = rs.roads.city_road_fit()
    shape = dict(waviness=fit["waviness"], break_cpm=fit["break_cpm"], waviness_high=fit["waviness_high"]) if two_slope \
        else {}
    road = RandomRoad(gd_n0_m3=64e-6, length_m=4000.0, seed=3, n_max_cpm=5.0, **shape)
    right = RightTrack.beside(road, 1.5, model)
    cl = road._coefficients
    cr = right._coefficients
    # the same PSD, bin by bin, to round-off
    assert np.allclose(np.abs(cr), np.abs(cl), rtol=1e-12, atol=0)
    n = np.arange(cl.size) / road.length_m
    rho = coherence_ratio(road, n, 1.5, model)
    on = np.abs(cl) > 0
    prod = cl[on] * np.conj(cr[on]) / np.abs(cl[on]) ** 2
    # the co-spectrum of every bin is rho exactly
    assert np.allclose(prod.real, rho[on], rtol=1e-12, atol=1e-15)
    edges = np.geomspace(0.02, 5.0, 9)
    nn = n[on]
    for lo, hi in zip(edges[:-1], edges[1:]):
        sel = (nn >= lo) & (nn < hi)
        k = sel.sum()
        # the quadrature term is +-sqrt(1 - rho^2) with random signs: its band mean is 0 within 5
        # standard errors sqrt(mean(1 - rho^2) / k)
        tol = 5 * math.sqrt(max(np.mean(1 - rho[on][sel] ** 2), 1e-30) / k)
        assert abs(prod.imag[sel].mean()) <= tol, (lo, hi)
    # and a Welch estimate from the sampled profiles sees it too
    from scipy import signal

    m = 2 ** 16
    hl, _ = road.profile(m)
    hr, _ = right.profile(m)
    fs = m / road.length_m
    f, coh = signal.coherence(hl, hr, fs=fs, nperseg=4096)
    sel = (f > 0.05) & (f < 1.0)
    target = coherence_ratio(road, f[sel], 1.5, model) ** 2
    assert np.mean(np.abs(coh[sel] - target)) < 0.05  # 31 half-overlapped segments of 4096: MSC bias and scatter about 0.03


def test_isotropic_coherence_is_a_k1_for_slope_two():
    from scipy import special

    from regen_suspension.tracks import isotropic_ratio

    n = np.array([0.01, 0.1, 0.5, 1.0])
    a = 2 * math.pi * n * 1.5
    assert np.allclose(isotropic_ratio(n, 1.5, 2.0), a * special.k1(a), rtol=1e-12)
    assert isotropic_ratio(np.array([0.0]), 1.5, 2.0)[0] == 1.0


def test_ammon_coherence_takes_the_road_class_and_its_half_point_is_in_rad_per_m():
    from regen_suspension.tracks import AMMON_CLASS_PARAMS, ammon_coherence, ammon_params

    b = 1.5
    for cls, (op, p, a) in AMMON_CLASS_PARAMS.items():
        road = rs.iso8608_road(cls)
        assert ammon_params(road) == (op, p, a, 2.0)
        # gamma^2 = 1/2 where (Omega B^a / Omega_p)^2 = 2^(1/p) - 1, Omega = 2 pi n in rad/m
        n_half = op * math.sqrt(2.0 ** (1.0 / p) - 1.0) / b**a / (2 * math.pi)
        assert coherence_ratio(road, np.array([n_half]), b, "ammon")[0] ** 2 == pytest.approx(0.5, rel=1e-12)
        assert ammon_coherence(np.array([0.0]), b, op, p, a)[0] == 1.0
    # smoother classes are more alike from side to side, where the tracks are alike at all: the fitted
    # tails cross (a larger p falls faster far out), for B = 1.5 m first at 0.47 cycles/m, where D's
    # gamma^2 is already below 0.18; so the order is checked up to 0.4 cycles/m (2.5 m waves)
    n = np.geomspace(0.01, 0.4, 50)
    g = [coherence_ratio(rs.iso8608_road(c), n, b, "ammon") for c in AMMON_CLASS_PARAMS]
    assert all(np.all(hi > lo) for hi, lo in zip(g, g[1:]))
    # the class is that of the road's level road_factor x Gd(n0): the city stand-in is class C, x4 class D
    city = rs.city_road()
    assert ammon_params(city)[:2] == AMMON_CLASS_PARAMS["C"][:2]
    assert ammon_params(city.scaled(4.0))[:2] == AMMON_CLASS_PARAMS["D"][:2]
    with pytest.raises(rs.ParameterError, match="class F.*A', 'B', 'C', 'D', 'E'.*isotropic"):
        ammon_params(rs.iso8608_road("F"))
    with pytest.raises(rs.ParameterError, match="coherence = 'ammon:gravel'.*ammon:major_road_concrete"):
        ammon_params(city, "ammon:gravel")


def test_isotropic_coherence_of_a_two_slope_road_is_the_2d_spectrum_s_line_integrals():
    from scipy import integrate

    from regen_suspension.tracks import isotropic_ratio, isotropic_ratio_two_slope

    road = rs.city_road()  # the stand-in: a slope w below the break, w2 above (data/city_road_standin.json)
    (_, nb, l1, r1, w1), (_, _, l2, r2, w2) = road._pieces()

    def g(n):  # the track PSD's two laws, unbounded (as the coherence takes them)
        return l1 * (n / r1) ** -w1 if n < nb else l2 * (n / r2) ** -w2

    def slope(n):
        return w1 if n < nb else w2

    # relative tolerances: quad's default absolute 1.5e-8 is a 1e-4 share of a PSD of 1e-4 m^3
    TIGHT = {"epsabs": 0.0, "epsrel": 1e-11}

    def s2d(k):  # 2D spectrum: the inverse Abel transform of g, by quadrature
        ub = [math.acosh(nb / k)] if k < nb else None
        return integrate.quad(lambda u: slope(k * math.cosh(u)) * g(k * math.cosh(u)) / (k * math.cosh(u)),
                              0.0, 40.0, points=ub, limit=400, **TIGHT)[0] / math.pi

    b = 1.5
    for n in (0.02, 0.1, 0.16, 0.5 * nb, 0.95 * nb):
        mb = math.sqrt(nb**2 - n**2)
        line = lambda m: s2d(math.hypot(n, m))  # noqa: E731
        # the PSD round trip: the 2D spectrum's line integral is the track PSD again
        gd = 2 * (integrate.quad(line, 0.0, mb, limit=400, **TIGHT)[0]
                  + integrate.quad(line, mb, np.inf, limit=400, **TIGHT)[0])
        assert gd == pytest.approx(g(n), rel=1e-6)  # quadrature to 1e-11 relative (measured 1e-15); 1e-6 leaves room
        # the cross-spectrum: the same line integral weighted by cos(2 pi m B), split at the line's kink m_b (where
        # it crosses the break circle): a weighted quadrature below, QAWF of the shifted tail (cos and sin) above
        w = 2 * math.pi * b
        tail_c = integrate.quad(lambda m: line(m + mb), 0.0, np.inf, weight="cos", wvar=w, limlst=200)[0]
        tail_s = integrate.quad(lambda m: line(m + mb), 0.0, np.inf, weight="sin", wvar=w, limlst=200)[0]
        lr = 2 * (integrate.quad(line, 0.0, mb, weight="cos", wvar=w, limit=400, **TIGHT)[0]
                  + tail_c * math.cos(w * mb) - tail_s * math.sin(w * mb))
        assert isotropic_ratio_two_slope(road, np.array([n]), b)[0] == pytest.approx(lr / g(n), abs=1e-5), n
    # above the break the 2D spectrum is the pure w2 one; and it is continuous across the break
    n = np.array([1.2 * nb, 3.0 * nb])
    assert np.array_equal(isotropic_ratio_two_slope(road, n, b), isotropic_ratio(n, b, w2))
    near = isotropic_ratio_two_slope(road, np.array([nb * (1 - 1e-9), nb * (1 + 1e-9)]), b)
    assert abs(near[0] - near[1]) < 1e-6


def test_full_car_roll_follows_the_coherence(city):
    model = V.thesis_car("full")
    rolls = {}
    for coh in ("identical", "ammon", "isotropic", "independent"):
        run = rs.simulate(city, rs.linear(1300.0), 50.0, 10.0, coherence=coh, vehicle=model)
        rolls[coh] = run.metrics()["rms_roll_acc_radps2"]
    assert rolls["identical"] < 1e-9
    # the roll input of bin k is 2 |c_k|^2 (1 - rho_k); on this road rho_ammon > rho_isotropic at every n
    n = np.geomspace(city.n_min_cpm, city.n_max_cpm, 400)
    assert np.all(coherence_ratio(city, n, model.track_m, "ammon") > coherence_ratio(city, n, model.track_m, "isotropic"))
    assert 0 < rolls["ammon"] < rolls["isotropic"] < rolls["independent"]


def test_presets_are_plausible():
    for name in V.PRESETS:
        for kind in ("half", "full"):
            df = V.plausibility(V.vehicle_preset(name, kind))
            assert df["ok"].all(), (name, kind, df)
    assert V.preset_law_scale(V.thesis_car()) == pytest.approx(1.0, rel=1e-12)  # the corners average 240 kg


def test_sized_generator_covers_the_scaled_law():
    bus = V.city_bus()
    g = V.sized_generator(bus)
    law = V.vehicle_damper(bus, "continuous_asymmetric").law
    zs = np.concatenate([-np.geomspace(2.0, 1e-3, 200), np.geomspace(1e-3, 2.0, 200)])
    peak = float(np.max(law.secant(zs)))
    thesis = rs.thesis_generator()
    car_peak = float(np.max(rs.regenerative().law.secant(zs)))
    # the same coverage k^2/Rc / peak secant as the thesis's generator has for the car's law
    assert g.motor_constant**2 / g.coil_resistance_ohm / peak == pytest.approx(
        thesis.motor_constant**2 / thesis.coil_resistance_ohm / car_peak, rel=1e-9)


@pytest.mark.parametrize("field,value,match", [
    ("a_m", 0.0, "a_m"), ("b_m", -1.0, "b_m"), ("track_m", 0.0, "track_m"),
    ("pitch_inertia_kgm2", 0.0, "pitch_inertia"), ("roll_inertia_kgm2", -5.0, "roll_inertia"),
    ("body_mass_kg", 0.0, "body_mass"), ("seat_x_m", 3.0, "seat_x_m.*on the body"),
    ("seat_y_m", 1.0, "seat_y_m.*within the track"), ("kind", "quarter", "kind"),
])
def test_bad_vehicle_input_is_named(field, value, match):
    with pytest.raises(rs.ParameterError, match=match):
        replace(V.thesis_car("full"), **{field: value})


def test_bad_road_input_is_named(tmp_path, city):
    with pytest.raises(rs.ParameterError, match="coherence = 'gaussian'.*isotropic"):
        rs.simulate(city, None, 50.0, 1.0, coherence="gaussian", vehicle=V.thesis_car())
    with pytest.raises(rs.ParameterError, match="speed_kmh"):
        rs.simulate(city, None, None, 1.0, vehicle=V.thesis_car())
    with pytest.raises(rs.ParameterError, match="4 wheels"):
        rs.simulate(city, [rs.conventional()] * 2, 50.0, 1.0, vehicle=V.thesis_car())
    p = tmp_path / "pair.csv"
    rows = ["distance_m,left_mm,right_mm"] + [f"{0.1 * k:.1f},{k % 3},{k % 5}" for k in range(20)]
    rows += [f"{0.1 * k:.1f},{k % 3}," for k in range(20, 25)]
    p.write_text("\n".join(rows) + "\n")
    with pytest.raises(rs.ProfileError, match="different lengths"):
        read_track_pair_csv(p)
    assert set(COHERENCE_MODELS) >= {"isotropic"}


def test_measured_pair_drives_the_full_car(tmp_path):
    x = np.arange(0.0, 120.0, 0.05)
    left = 0.005 * np.sin(2 * math.pi * x / 7.0)
    right = 0.005 * np.sin(2 * math.pi * x / 7.0 + 0.8)
    p = tmp_path / "pair.csv"
    p.write_text("distance_m,left_m,right_m\n" + "\n".join(f"{a:.2f},{b:.6f},{c:.6f}" for a, b, c in zip(x, left, right)))
    pair = read_track_pair_csv(p, detrend=False)
    run = rs.simulate(pair, rs.conventional(), 36.0, 10.0, vehicle=V.thesis_car())
    roads = run.case.roads
    # the rear wheels read the profile one wheelbase behind the front ones
    xo_f, _ = roads[0].sample(10.0, run.case.dt_s, 10)
    xo_r, _ = roads[2].sample(10.0, run.case.dt_s, 10)
    lag = V.thesis_car().wheelbase_m
    assert xo_f[0] == pytest.approx(-np.interp(lag, x, left), abs=1e-6)
    assert xo_r[0] == pytest.approx(-left[0], abs=1e-12)
    assert run.metrics()["rms_roll_acc_radps2"] > 0


def test_parallel_units_are_one_generator_with_divided_resistances(city):
    # n units side by side (same EMF, currents add) against the equivalent single generator: the
    # harvest is n times what one unit carrying 1/n of the force would give, to round-off
    bus = V.city_bus("half")
    g, c, n = V.sized_circuit(bus, sizing="units")
    assert n == math.ceil(V.preset_law_scale(bus))
    thesis_g, thesis_c = rs.thesis_generator(), rs.thesis_circuit()
    assert g.coil_resistance_ohm * n == pytest.approx(thesis_g.coil_resistance_ohm, rel=1e-15)
    assert c.battery_resistance_ohm * n == pytest.approx(thesis_c.battery_resistance_ohm, rel=1e-15)
    assert g.motor_constant == thesis_g.motor_constant
    law = V.vehicle_damper(bus, "continuous_symmetric")
    run = rs.simulate(city, law, 50.0, 10.0, generator=g, circuit=c, vehicle=bus)
    unit = rs.simulate(city, replace(law, law=V.scale_law(law.law, 1.0 / n)), 50.0, 10.0, generator=thesis_g, circuit=thesis_c, vehicle=bus)
    # not the same motion (the unit alone gives 1/n of the force), so compare one instant's circuit law:
    # the total current at a given Zdot is n times a unit's at the unit's share of the target
    from regen_suspension.circuit import damper_force
    from regen_suspension.model import pack_params

    corner = bus.corners()[0]
    p_all = pack_params(corner, law, g, c)
    p_one = pack_params(corner, replace(law, law=V.scale_law(law.law, 1.0 / n)), thesis_g, thesis_c)
    for zd in (-0.8, -0.2, -0.03, 0.02, 0.1, 0.5, 1.2):
        f_all, _, i_all, re_all, mode_all, _ = damper_force(zd, 0.0, p_all)
        f_one, _, i_one, re_one, mode_one, _ = damper_force(zd, 0.0, p_one)
        assert mode_all == mode_one
        assert f_all == pytest.approx(n * f_one, rel=1e-9)
        assert i_all == pytest.approx(n * i_one, rel=1e-9)
    # and the coil sizing keeps the current (F / k) of the car: the battery gets far less
    g2, c2, n2 = V.sized_circuit(bus, sizing="coil")
    assert n2 == 1 and g2.motor_constant == pytest.approx(thesis_g.motor_constant * V.preset_law_scale(bus))
    coil = rs.simulate(city, law, 50.0, 10.0, generator=g2, circuit=c2, vehicle=bus).metrics()
    assert run.metrics()["total_energy_wh_per_km"] > 3 * coil["total_energy_wh_per_km"]
    assert unit.metrics()["total_energy_wh_per_km"] > 0


@pytest.mark.parametrize("kind", ["half", "full"])
def test_kernel_matches_solve_ivp_on_the_same_rhs(kind):
    # the plain-Python right-hand side of every model (evaluate_body), integrated by DOP853, against
    # the compiled kernel. (2.4.25) is C1 at Zdot = 0, so RK4 keeps its order: measured 2.4e-8 (half)
    # and 2.0e-7 (full car) of each coordinate's amplitude; 2e-6 is ten times the larger
    from scipy.integrate import solve_ivp

    model = V.thesis_car(kind)
    sine = rs.SineRoad(0.01, 2.0)
    damper = rs.regenerative("continuous_symmetric")
    case = rs.simulation.prepare_case(sine, damper, 40.0, 3.0, right_phase_rad=1.0, vehicle=model)
    run = rs.simulate(sine, damper, 40.0, 3.0, right_phase_rad=1.0, vehicle=model)
    f = rs.make_rhs(case)
    sol = solve_ivp(f, (0, 3.0), case.y0, method="DOP853", rtol=1e-11, atol=1e-13, t_eval=run.t)
    nb = model.n_body
    for q in range(2 * nb):
        sim = run.body("disp" if q % 2 == 0 else "rate")[:, q // 2]
        scale = np.abs(sol.y[q]).max()
        assert np.abs(sim - sol.y[q]).max() < 2e-6 * scale, q
    for j, w in enumerate(model.wheels):
        sim = run.corner(w).cols["xu_m"]
        ref = sol.y[2 * nb + 3 * j]
        assert np.abs(sim - ref).max() < 2e-6 * np.abs(ref).max(), w
    with pytest.raises(rs.ParameterError, match="bounce_m"):
        f(0.0, np.zeros(3))


def test_unrolled_kernels_are_the_generic_kernel_to_the_last_bit(city):
    # the unrolled loops are written from the template into the keyed compiled folder, not the package
    from regen_suspension import jit_cache, simulation, unrolled

    kernels = unrolled.runs()
    written = Path(sys.modules[unrolled.MODULE].__file__)
    assert written.parent == jit_cache.cache_folder() and jit_cache.CODE_KEY in written.parts
    assert written.read_text() == unrolled.source()
    assert not list(jit_cache.PACKAGE_DIR.rglob("*unrolled_kernels*"))
    assert all(fn._cache._cache_path == str(jit_cache.cache_folder()) for fn in kernels.values())
    cases = lambda: [  # noqa: E731
        simulation.prepare_case(city, rs.regenerative(), 50.0, 4.0),
        simulation.prepare_case(rs.SineRoad(0.02, 8.0), rs.fixed_re(30.0), None, 3.0),
        simulation.prepare_case(city, rs.regenerative("continuous_asymmetric", "voltage_switched"), 60.0, 3.0),
        rs.simulation.prepare_case(rs.SineRoad(0.01, 1.5), rs.regenerative(), 40.0, 3.0, vehicle=V.thesis_car("half")),
        rs.simulation.prepare_case(city, rs.fixed_re(20.0), 50.0, 3.0, vehicle=V.thesis_car("full")),
        rs.simulation.prepare_case(city, rs.regenerative("continuous_symmetric"), 70.0, 3.0, vehicle=V.thesis_car("full")),
    ]
    unrolled = [rec.copy() for _, rec, _ in run_cases(cases())]
    generic = [rec.copy() for _, rec, _ in run_cases(cases(), generic=True)]
    for a, b in zip(unrolled, generic):
        assert np.array_equal(a, b, equal_nan=True)


def test_the_vehicle_panel_runs_the_sizing_its_hint_names():
    from regen_suspension import widgets as RW

    panel = RW.VehiclePanel(vehicle="city bus", speed_kmh=30.0)
    assert "8 thesis generators side by side per wheel" in panel.notes["vehicle"].value
    # what it ran is that sizing: the same run with 8 units at each wheel, not the one longer coil
    bus = RW.vehicle_by_choice("city bus", 0.6)
    length = max(1000.0, RW.VEHICLE_RUN_S * 30.0 / 3.6 + bus.wheelbase_m + 1.0)
    road = RW.road_by_choice("city (stand-in)", 1.0, length_m=length)
    law = V.vehicle_damper(bus, "continuous_symmetric")
    runs = {}
    for sizing in ("units", "coil"):
        g, c, n = V.sized_circuit(bus, sizing=sizing)
        runs[sizing] = rs.simulate(road, law, 30.0, RW.VEHICLE_RUN_S, generator=g, circuit=c, record_dt_s=RW.RECORD_DT_S, vehicle=bus).metrics()["total_energy_wh_per_km"]
    assert panel.result["metrics"]["total_energy_wh_per_km"] == runs["units"] != runs["coil"]
    panel.controls["vehicle"].value = "thesis car"
    assert "1 thesis generator side by side per wheel" in panel.notes["vehicle"].value


def test_one_make_rhs_for_every_model_and_the_quarter_car_is_one_of_them():
    # make_rhs(case) of a quarter-car case and make_rhs(p, xo, vo) of its parameter vector are the
    # same function: the same evaluate_body with one body coordinate over one wheel
    sine = rs.SineRoad(0.01, 2.0)
    case = rs.simulation.prepare_case(sine, rs.regenerative("continuous_symmetric"), None, 2.0)
    f_case = rs.make_rhs(case)
    f_p = rs.make_rhs(case.p, *sine.functions())
    y = np.array([0.003, -0.05, 0.001, 0.2, 0.0])
    for t in (0.0, 0.137, 1.3):
        assert np.array_equal(f_case(t, y), f_p(t, y))
    assert case.state_layout == rs.STATE_LAYOUT
    with pytest.raises(rs.ParameterError, match="road displacement and rate"):
        rs.make_rhs(case.p)


def test_every_model_has_the_same_guards(city):
    car = V.thesis_car("full")
    with pytest.raises(rs.ParameterError, match="max_input_hz = 500 Hz"):
        rs.simulation.prepare_case(rs.SineRoad(0.01, 1e6), rs.regenerative(), 40.0, 1.0, vehicle=car)
    with pytest.raises(rs.ParameterError, match="max_input_hz = 5 Hz"):
        rs.simulation.prepare_case(rs.SineRoad(0.01, 8.0), rs.regenerative(), 40.0, 1.0, max_input_hz=5.0, vehicle=car)
    with pytest.raises(rs.ParameterError, match="more than max_memory_mb = 1"):
        rs.simulation.prepare_case(city, rs.regenerative(), 50.0, 60.0, max_memory_mb=1.0, vehicle=car)
    with pytest.raises(rs.ParameterError, match="speed_kmh = '50': must be a number"):
        rs.simulation.prepare_case(city, rs.regenerative(), "50", 1.0, vehicle=car)
    fine = rs.simulation.prepare_case(city, rs.regenerative(), 50.0, 1.0, dt_max_s=2e-4, vehicle=car)
    assert fine.dt_s <= 2e-4


def test_the_quarter_car_run_is_its_own_corner_and_balances_like_a_vehicle(city):
    run = rs.simulate(city, rs.regenerative(), 50.0, 10.0)
    assert run.wheels == ("",) and run.corner("") is run
    with pytest.raises(rs.ParameterError, match="one wheel"):
        run.corner("fl")
    b = run.energy_balance()
    # the balance of every model, summed over corners with the body's kinetic energy, is for the
    # quarter car the quarter car's own formula, term by term (the same operations in the same order)
    c, v, t = run.cols, run.vehicle, run.t
    stored = (0.5 * v.ms_kg * c["vs_mps"] ** 2 + 0.5 * v.mu_kg * c["vu_mps"] ** 2 + 0.5 * v.ks_n_per_m * c["z_m"] ** 2
              + 0.5 * v.kt_n_per_m * (c["xu_m"] - c["road_m"]) ** 2)
    assert b == {"road_work_j": float(np.trapezoid(-c["tyre_dyn_n"] * c["road_mps"], t)),
                 "damper_j": float(np.trapezoid(c["pod_w"], t)),
                 "tyre_damping_j": float(np.trapezoid(v.ct_ns_per_m * (c["vu_mps"] - c["road_mps"]) ** 2, t)),
                 "stored_change_j": float(stored[-1] - stored[0])}


def test_one_prepare_and_one_simulate_for_every_model(city):
    # the quarter car and the half and full car go through the same prepare_case and simulate; the
    # model decides the case and the run, and the vehicle-only arguments are refused for the quarter car
    full = V.thesis_car("full")
    case = rs.simulation.prepare_case(city, rs.regenerative(), 50.0, 2.0, vehicle=full, coherence="ammon")
    assert case.model is full and case.run_type is V.VehicleRun and case.info["coherence"] == "ammon"
    run = rs.simulate(city, rs.regenerative(), 50.0, 2.0, vehicle=full, coherence="ammon")
    assert isinstance(run, V.VehicleRun) and np.array_equal(run.records, case.result(
        next(rec for _, rec, _ in run_cases([case]))).records)
    quarter = rs.simulate(city, rs.regenerative(), 50.0, 2.0)
    assert isinstance(quarter, rs.Run) and quarter.corner("") is quarter
    with pytest.raises(rs.ParameterError, match=r"\['coherence'\] given for the quarter car"):
        rs.simulate(city, rs.regenerative(), 50.0, 2.0, coherence="ammon")


def test_every_run_is_a_run(city):
    # one run type: a half or full car's run is a Run with the same protocol as the quarter car's
    full = rs.simulate(city, rs.regenerative(), 50.0, 3.0, vehicle=V.thesis_car("full"))
    quarter = rs.simulate(city, rs.regenerative(), 50.0, 3.0)
    for run in (full, quarter):
        assert isinstance(run, rs.Run)
        assert all(isinstance(run.corner(w), rs.Run) for w in run.wheels)
        assert run.dt_s == pytest.approx(1e-3, rel=0.5) and run.t.size == len(run.df)
        w = run.window(1.0, 2.0)
        assert all(len(v) == len(w[next(iter(w))]) for v in w.values()) and 0.9 < len(next(iter(w.values()))) * run.dt_s < 1.1
        assert set(run.energy_balance()) == {"road_work_j", "damper_j", "tyre_damping_j", "stored_change_j"}
    assert repr(full).startswith("VehicleRun(") and repr(quarter).startswith("Run(")
    assert "force_n_fl" in full.window(1.0, 2.0) and "force_n" in quarter.window(1.0, 2.0)


def test_a_kept_vehicle_study_is_the_computed_one_and_keyed_by_every_input(tmp_path, monkeypatch):
    """``cache=True`` keeps a study's table; the same inputs load it, another input computes another."""
    import pandas as pd

    from regen_suspension.vehicle_studies import VehicleStudy

    monkeypatch.setenv("REGEN_CACHE_DIR", str(tmp_path))
    study = VehicleStudy(run_s=4.0)
    roads = {"city": rs.city_road(seed=2008, length_m=200.0)}
    args = ("thesis_car", roads, ["continuous_symmetric"], 40.0)
    fresh = study.full_vs_quarter(*args)
    kept = study.full_vs_quarter(*args, cache=True)
    files = sorted(tmp_path.glob("vehicle-full-vs-quarter-*.pkl"))
    assert len(files) == 1
    pd.testing.assert_frame_equal(kept, fresh)  # what is kept is what was computed
    stamp = files[0].stat().st_mtime_ns
    pd.testing.assert_frame_equal(study.full_vs_quarter(*args, cache=True), fresh)
    assert files[0].stat().st_mtime_ns == stamp, "the same inputs load the kept table"
    # another seat (the study's own setting) and another road seed: each its own file and its own numbers
    seat = VehicleStudy(run_s=4.0, seat_fraction=0.3).full_vs_quarter(*args, cache=True)
    seed = study.full_vs_quarter("thesis_car", {"city": rs.city_road(seed=2009, length_m=200.0)},
                                 ["continuous_symmetric"], 40.0, cache=True)
    assert len(list(tmp_path.glob("vehicle-full-vs-quarter-*.pkl"))) == 3
    assert not np.allclose(seat["seat_wk_rms_mps2"], fresh["seat_wk_rms_mps2"])
    assert not np.allclose(seed["full_car_wh_per_km"], fresh["full_car_wh_per_km"])
