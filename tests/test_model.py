"""The quarter car against physics that cannot lie."""
import math
from dataclasses import replace

import numpy as np
import pandas as pd
import pytest
from scipy.integrate import solve_ivp

import regen_suspension as rs
from regen_suspension import _layout as L
from regen_suspension.metrics import energy_balance
from regen_suspension.model import make_rhs
from regen_suspension.roads import MeasuredRoad
from regen_suspension.simulation import prepare_case, run_cases, run_many


def _step_road(height_m=0.02, ramp_m=0.3, at_m=5.0, length_m=40.0, dx=0.01):
    """Smooth step up (raised-cosine ramp), elevation positive up; sampled to 500 Hz at 36 km/h (max_input_hz)."""
    x = np.arange(0.0, length_m + dx / 2, dx)
    s = np.clip((x - at_m) / ramp_m, 0.0, 1.0)
    h = height_m * 0.5 * (1 - np.cos(math.pi * s))
    return MeasuredRoad(x, h, "step up")


def test_flat_road_stays_at_rest():
    # equilibrium coordinates (erratum E1): no road input, no motion; gravity is already balanced
    flat = MeasuredRoad(np.linspace(0, 100, 2001), np.zeros(2001), "flat")
    for d in (rs.conventional(), rs.regenerative()):
        run = rs.simulate(flat, d, 36.0, 5.0)
        assert np.max(np.abs(run.df[["xs_m", "xu_m", "vs_mps", "vu_mps"]].to_numpy())) == 0.0
        assert np.allclose(run.df["tyre_n"], rs.thesis_vehicle().static_tyre_load_n, rtol=1e-15)


@pytest.mark.parametrize("damper", [rs.conventional(), rs.regenerative("continuous_symmetric")])
def test_step_up_compresses_first(damper):
    run = rs.simulate(_step_road(), damper, 36.0, 3.0)
    df = run.df
    # elevation up is road displacement down-negative: xo < 0 after the step
    assert df["road_m"].iloc[-1] == pytest.approx(-0.02, abs=1e-12)
    z = df["z_m"].to_numpy()
    first = np.argmax(np.abs(z) > 0.01 * np.abs(z).max())
    assert z[first] > 0, "the suspension must go into compression (z = xs - xu > 0) first"
    zd = df["zdot_mps"].to_numpy()
    assert zd[np.argmax(np.abs(zd) > 0.01 * np.abs(zd).max())] > 0


def test_tyre_force_never_negative():
    # 0.01 m at 9 Hz drives the wheel off the road (road acceleration 32 m/s^2)
    run = rs.simulate(rs.SineRoad(0.01, 9.0), rs.regenerative(), None, 20.0)
    df = run.df
    off = df["tyre_n"].to_numpy() <= 0.0
    assert off.mean() > 0.05, "the scenario must lift the wheel off for the test to mean anything"
    assert np.all(df["tyre_n"].to_numpy() >= 0.0)
    # airborne: the wheel feels only the suspension (and gravity, through -W about equilibrium)
    v = rs.thesis_vehicle()
    fs = v.ks_n_per_m * df["z_m"].to_numpy()
    free = (df["force_n"].to_numpy() + fs + v.static_tyre_load_n) / v.mu_kg
    assert np.allclose(df["au_mps2"].to_numpy()[off], free[off], rtol=1e-12, atol=1e-9)


def test_linear_case_matches_analytic_frequency_response():
    """Fixed Re, shunt only, no lift-off: steady state equals the linear state-space response."""
    re = 100.0
    g = rs.thesis_generator()
    c = g.motor_constant**2 / (g.coil_resistance_ohm + re)
    freqs = np.round(np.linspace(0.5, 15.0, 30), 6)
    amp = 1e-3
    sw = rs.sine_sweep(freqs, amp, rs.fixed_re(re), circuit=rs.thesis_circuit(charging=False))
    assert (sw["error"] == "").all()
    assert sw["liftoff_fraction"].max() == 0.0
    assert sw["charging_fraction"].max() == 0.0
    ref = rs.linear_frequency_response(rs.thesis_vehicle(), c, freqs)
    for col, rcol in (("acc_trans", "acc"), ("disp_trans", "disp"), ("rel_trans", "rel")):
        err = np.abs(sw[col].to_numpy() / ref[rcol].to_numpy() - 1)
        assert err.max() < 0.005, f"{col}: max error {err.max():.2e} at {freqs[err.argmax()]} Hz"


def test_energy_balance_on_random_road(city):
    # work the road does on the tyre = damper + tyre dissipation + change in stored energy.
    # dt_s = 1e-4: the trapezoid rule on power samples is then accurate to ~1e-4 of the work.
    road = city.with_(length_m=300.0)
    run = rs.simulate(road, rs.regenerative("continuous_asymmetric"), 50.0, 20.0, dt_s=1e-4)
    assert run.metrics()["liftoff_fraction"] == 0.0, "the balance below holds with the wheel on the road"
    e = energy_balance(run)
    lhs = e["road_work_j"]
    rhs = e["damper_j"] + e["tyre_damping_j"] + e["stored_change_j"]
    assert lhs > 100.0  # a real excitation, not 0 = 0
    assert rhs == pytest.approx(lhs, rel=0.01)


@pytest.mark.parametrize("name, tol", [
    # (2.4.25) is C1 at Zdot = 0: RK4 keeps its 4th order; measured ~2e-7 of the amplitude
    ("continuous_symmetric", 1e-6),
    # (2.4.24) has a slope jump at Zdot = 0 (470 vs 3269 N s/m): RK4 is locally 2nd order at every
    # crossing, so the global error is O(dt^2); measured 2.7e-6 of the amplitude at dt = 1 ms
    ("continuous_asymmetric", 1e-5),
])
def test_kernel_matches_solve_ivp_on_the_same_rhs(name, tol):
    road = rs.SineRoad(0.01, 2.0)
    d = rs.regenerative(name)
    case = prepare_case(road, d, None, 3.0)
    run = rs.simulate(road, d, None, 3.0)
    xo, vo = road.functions()
    sol = solve_ivp(make_rhs(case.p, xo, vo), (0, 3.0), case.y0, method="DOP853", rtol=1e-11, atol=1e-13,
                    t_eval=run.t)
    for q, col in enumerate(("xs_m", "vs_mps", "xu_m", "vu_mps")):
        scale = np.abs(sol.y[q]).max()
        assert np.abs(run.cols[col] - sol.y[q]).max() < tol * scale, col


def _convergence_cases():
    """Every damper and every switching policy, on a sine at the body mode and at wheel hop, and on a road."""
    dampers = [("conventional", rs.conventional), ("fixed Re 40 ohm", lambda: rs.fixed_re(40.0))]
    for law in ("discontinuous_asymmetric", "continuous_asymmetric", "continuous_symmetric"):
        for pol in ("feasible", "voltage_switched", "as_printed"):
            dampers.append((f"{law} {pol}", lambda law=law, pol=pol: rs.regenerative(law, pol)))
    cases = []
    for label, make in dampers:
        for f in (1.0, 9.0):
            cases.append((f"sine {f:g} Hz, {label}", lambda make=make, f=f: (rs.SineRoad(0.01, f), make(), None, 20.0, None)))
        cases.append((f"city 50 km/h, {label}",
                      lambda make=make: (rs.city_road(length_m=400), make(), 50.0, None, None)))
    # above wheel hop, where a voltage-switched step holds a switch and a kink of Re's law at once: located whole
    # (held in each mode to the step's end, not piece by piece), the voltage-switched case moved disp_trans by 3.75e-3 under halving
    for label, make in (dampers[1], ("discontinuous_asymmetric voltage_switched", dampers[3][1])):
        cases.append((f"sine 14.1 Hz, {label}", lambda make=make: (rs.SineRoad(0.01, 14.1), make(), None, 20.0, None)))
    ind = rs.thesis_generator(inductance=True)
    cases.append(("sine 9 Hz, continuous asymmetric feasible, inductance",
                  lambda: (rs.SineRoad(0.01, 9.0), rs.regenerative(), None, 20.0, ind)))
    cases.append(("city 50 km/h, discontinuous asymmetric voltage_switched, inductance",
                  lambda: (rs.city_road(length_m=400), rs.regenerative("discontinuous_asymmetric", "voltage_switched"),
                           50.0, None, ind)))
    return cases


CONVERGENCE_CASES = _convergence_cases()
#: metrics that are themselves a force error relative to the target: their change is judged in absolute terms
#: against the target's scale (0.1 % of it), since their own relative change divides by a small error (with the
#: feasible policy the error is round-off, ~1e-13 N, and has no meaningful relative change at all)
TRACKING_METRICS = {"tracking_rel": None, "tracking_rms_n": "peak_force_n"}


#: (case, metric) pairs that do not yet meet the rule, with the cause; asserted as strict xfails below, so a fix shows
KNOWN_UNRESOLVED = {
    ("sine 9 Hz, continuous_symmetric voltage_switched", "tracking_rms_n"):
        "the force error lives in the infeasible band just above the threshold, which Zdot crosses within one "
        "sample at wheel hop; the estimator does not integrate the error over the band (2.8e-3 of the peak force)",
    ("sine 9 Hz, continuous asymmetric feasible, inductance", "disp_trans"):
        "with the inductance di/dt jumps where the current changes sign while charging; that event is not "
        "located (1.3e-3 at the default step, first order)",
}


def _halved(make):
    road, damper, speed, dur, gen = make()
    base = prepare_case(road, damper, speed, dur, generator=gen)
    a = rs.simulate(road, damper, speed, dur, dt_s=base.dt_s, generator=gen).metrics()
    b = rs.simulate(road, damper, speed, dur, dt_s=base.dt_s / 2, generator=gen).metrics()
    return a, b


@pytest.mark.parametrize("label, make", CONVERGENCE_CASES, ids=[c[0] for c in CONVERGENCE_CASES])
def test_halving_the_step_changes_no_metric_by_more_than_0_1_percent(label, make):
    a, b = _halved(make)
    known = [m for (c, m) in KNOWN_UNRESOLVED if c == label]
    a, b = a.drop(known), b.drop(known)
    for k, scale in TRACKING_METRICS.items():
        if k in a:
            ref = 1.0 if scale is None else b[scale]
            assert abs(a[k] - b[k]) <= 1e-3 * ref, f"{label}: {k} changed by {abs(a[k] - b[k]) / ref:.2e} of its scale"
    rel = (a / b - 1).abs().drop(list(TRACKING_METRICS), errors="ignore")
    rel = rel[(a != 0) | (b != 0)].dropna()  # a metric that is 0 at both steps (no lift-off) agrees exactly
    assert len(rel) >= 6  # a real comparison, not an empty one
    assert rel.max() <= 1e-3, f"{label}: {rel.idxmax()} changed by {rel.max():.2e}"


@pytest.mark.parametrize("label, metric", list(KNOWN_UNRESOLVED), ids=[f"{c}: {m}" for c, m in KNOWN_UNRESOLVED])
@pytest.mark.xfail(strict=True, reason="known step dependence, see KNOWN_UNRESOLVED")
def test_known_unresolved_step_dependence(label, metric):
    a, b = _halved(dict(CONVERGENCE_CASES)[label])
    scale = b[TRACKING_METRICS[metric]] if TRACKING_METRICS.get(metric) else b[metric]
    assert abs(a[metric] - b[metric]) <= 1e-3 * abs(scale)


def test_inductance_small_time_constant_recovers_ideal_damper():
    road = rs.SineRoad(0.01, 1.0)
    ideal = rs.simulate(road, rs.regenerative(), None, 4.0).metrics()
    g = rs.thesis_generator(inductance=True, inductance_model="td_rc", delay_time_s=1e-4)  # L_e = T_d Rc = 1.1 mH
    lagged = rs.simulate(road, rs.regenerative(), None, 4.0, generator=g).metrics()
    # the force lags the target by ~L_e/R <= 1e-6 s: peak force and power agree to 1e-3
    for col in ("peak_force_n", "mean_pog_w", "acc_trans"):
        assert lagged[col] == pytest.approx(ideal[col], rel=1e-3), col


def test_inductance_energy_balance_includes_magnetic_energy():
    g = rs.thesis_generator(inductance=True, inductance_model="td_rc", delay_time_s=0.025)
    run = rs.simulate(rs.SineRoad(0.01, 9.0), rs.regenerative(), None, 2.0, generator=g)
    df = run.df
    le = g.inductance_h
    t = df.index.to_numpy()
    p_el = df["por_w"] + df["pdiode_w"] + df["prb_w"] + df["pob_w"]
    # generator power = electrical losses + battery + d/dt(L i^2 / 2)
    lhs = np.trapezoid(df["pog_w"], t)
    rhs = np.trapezoid(p_el, t) + 0.5 * le * (df["current_a"].iloc[-1] ** 2 - df["current_a"].iloc[0] ** 2)
    assert lhs > 10.0
    assert rhs == pytest.approx(lhs, rel=2e-3)  # trapezoid on ~2000 samples of a kinked signal
    # and with T_d = 25 ms the force no longer follows the target at 9 Hz
    err = (df["force_n"] - df["target_n"]).abs().max() / df["target_n"].abs().max()
    assert err > 0.1


def test_diverging_run_names_time_and_case():
    case = prepare_case(rs.SineRoad(0.01, 1.0), rs.conventional(), None, 5.0, name="sabotaged")
    case.p[L.CT] = -2e5  # negative tyre damping: an unstable system, only reachable by editing internals
    from regen_suspension.simulation import SimulationError, divergence_message, run_cases

    (_, _, status), = run_cases([case])
    assert status > 0
    msg = divergence_message(case, status)
    assert "sabotaged" in msg and "diverged at t = " in msg
    with pytest.raises(SimulationError, match=r"case 'sabotaged' diverged at t = [0-9.]+ s"):
        with pytest.warns(RuntimeWarning, match="1 of 1 cases failed"):
            run_many([case], lambda r: r.metrics(), errors="raise")


def test_sweep_keeps_finished_cases_when_one_fails():
    ok1 = prepare_case(rs.SineRoad(0.01, 1.0), rs.conventional(), None, 20.0, name="ok 1")
    bad = prepare_case(rs.SineRoad(0.01, 2.0), rs.conventional(), None, 20.0, name="bad")
    bad.p[L.CT] = -2e5
    ok2 = prepare_case(rs.SineRoad(0.01, 3.0), rs.conventional(), None, 20.0, name="ok 2")
    with pytest.warns(RuntimeWarning, match="1 of 3 cases failed"):
        df = run_many([ok1, bad, ok2], lambda r: r.metrics())
    assert list(df["error"] == "") == [True, False, True]
    assert "bad" in df.loc[1, "error"] and "diverged" in df.loc[1, "error"]
    assert np.isfinite(df.loc[[0, 2], "acc_trans"]).all() and math.isnan(df.loc[1, "acc_trans"])


def test_batches_give_the_results_of_single_runs():
    # the cases of one batch are shared among the cores (a thread each, longest first); each case must come
    # out bit-identical to a run of its own, whatever thread ran it and whatever ran beside it
    road = rs.city_road(length_m=300.0)
    cases = [prepare_case(road, rs.regenerative(), 20.0, 20.0)] + \
        [prepare_case(rs.SineRoad(0.01, f), rs.conventional(), None, 3.0) for f in (1.0, 3.0, 9.0)]
    together = [rec.copy() for _, rec, _ in run_cases(cases)]
    for case, rec in zip(cases, together):
        (_, alone, _), = run_cases([case])
        assert np.array_equal(alone, rec)


def test_the_integrator_holds_modes_in_its_own_state_not_in_the_parameters():
    # a voltage-switched case holds a circuit mode at every located switch; the parameter rows it
    # is given must come back unchanged (they are shared, read-only input)
    from regen_suspension import integrator
    from regen_suspension.simulation import prepare_case

    case = prepare_case(rs.SineRoad(0.01, 1.5), rs.regenerative("continuous_asymmetric", "voltage_switched"), None, 4.0)
    P = case.wheel_params.copy()
    before = P.copy()
    geo = case.geometry
    out = np.empty(case.n_records * case.width)
    none = np.empty(0)
    status = integrator.run_one(P, np.ascontiguousarray(geo[:, :3]), case.inv_mass, case.n_body, case.dt_s,
                                case.n_steps, none, none, case.sine, np.ascontiguousarray(geo[:, 3]), case.y0,
                                case.rec_start, case.stride, out, case.width, none)
    assert status == -1
    modes = out.reshape(-1, case.width)[:, 11]
    assert np.count_nonzero(np.diff(modes)) > 4  # the run did switch (and locate) several times
    assert np.array_equal(P, before)


def test_a_held_integration_run_with_no_mode_held_is_the_held_one_to_the_bit():
    # around a located switch the refinement integrates with the start's modes held; where every stage chose
    # those modes anyway it runs with none held (once, not twice): that must be the held integration to the bit,
    # and, where it says so ("kept"), the integration with none held too. And the crossing's state at the
    # switch it returns is the held integration to that fraction (kept from the search, not run again)
    from regen_suspension import integrator as I
    from regen_suspension.model import N_AUX

    d = rs.regenerative("discontinuous_asymmetric", "voltage_switched")  # kinks at 0 and the knees, the clamp
    case = prepare_case(rs.SineRoad(0.01, 9.0), d, None, 1.0)
    (_, rec, _), = run_cases([case])
    rec = rec.reshape(-1, case.width)
    modes_ch = rec[:, 11]
    rows = sorted({r + k for r in np.flatnonzero(np.diff(modes_ch)) for k in (-1, 0, 1)} - {-1, len(rec) - 1})
    assert len(rows) > 20
    P, geo = case.wheel_params, np.ascontiguousarray(case.geometry[:, :3])
    hold = np.zeros(1, np.int64)
    mdl = (P, geo, case.inv_mass, case.n_body, hold)
    n = case.y0.size
    ws = (np.empty((I.WS_ROWS, n)), np.empty((2, 1, N_AUX)))
    held, unheld, tracked, qb = np.empty(n), np.empty(n), np.empty(n), np.empty(n)
    tally = {"kept": 0, "held": 0, "differ": 0, "crossings": 0}
    for r in rows:
        x = np.array([rec[r, 0], rec[r, 1], rec[r, 3], rec[r, 4], case.y0[4]])
        u0, w0, u2, w2 = rec[r, 12], rec[r, 13], rec[r + 1, 12], rec[r + 1, 13]
        uu = np.array([[u0], [w0], [0.5 * (u0 + u2)], [0.5 * (w0 + w2)], [u2], [w2]])
        modes = np.array([modes_ch[r]])
        for sa, sc in ((0.0, 1.0), (0.0, 0.25), (0.25, 0.5), (0.5, 0.75), (0.75, 1.0)):
            I._held(hold, modes)
            I._kinked_pieces(x, uu, sa, sc, case.dt_s, mdl, held, ws)
            I._release(hold)
            I._kinked_pieces(x, uu, sa, sc, case.dt_s, mdl, unheld, ws)
            kept = I._tracked_kinked(x, uu, sa, sc, case.dt_s, mdl, tracked, ws, modes)
            assert hold[0] == L.FORCE_NONE  # released
            assert np.array_equal(tracked, held), (r, sa, sc)
            if kept:
                assert np.array_equal(tracked, unheld), (r, sa, sc)
            tally["kept" if kept else "held"] += 1
            tally["differ"] += not np.array_equal(held, unheld)
            zx, zy = I._wheel_rate_jit(x, 0, geo, 1), I._wheel_rate_jit(held, 0, geo, 1)
            zs = I.switch_velocity(zx, zy, P[0])
            if (zx - zs) * (zy - zs) < 0.0:  # a switch in the piece: the crossing's state at its fraction
                I._held(hold, modes)
                b = I._crossing(x, uu, sa, sc, case.dt_s, mdl, 0, zx - zs, zy - zs, zs, held, qb, ws)
                I._kinked_pieces(x, uu, sa, b, case.dt_s, mdl, tracked, ws)
                I._release(hold)
                assert sa < b <= sc and np.array_equal(qb, tracked), (r, sa, sc)
                tally["crossings"] += 1
    # both ways were taken, on pieces where the held and the free integrations differ
    assert tally["kept"] > 20 and tally["held"] > 10 and tally["differ"] > 10 and tally["crossings"] > 10, tally


def test_every_located_switch_step_is_the_exact_step_of_the_jumping_right_hand_side():
    # each step of a fixed-Re run in which the circuit mode switches, redone from its recorded start, against
    # DOP853 on the same right-hand side (rtol 1e-13) over that one step. The search for a switch must hand the
    # refinement a state strictly past the switch velocity: where it stopped on it to the last bit (it did, in
    # about 1 in 4 switches), a switch into charging restarted in the shunt and the step missed by 2e-6 to
    # 3.4e-5 m/s (of Zdot ~0.05 m/s). Bound 1e-7 m/s: RK4's local error on the dt/4 pieces either side of a
    # located switch is 3e-11 to 3.2e-9 m/s here (measured), and the bound is 20 times under the smallest miss
    from regen_suspension import integrator as I
    from regen_suspension.model import N_AUX

    amp, f_hz = 0.01, 9.0
    case = prepare_case(rs.SineRoad(amp, f_hz), rs.fixed_re(40.0), None, 1.0)
    (_, rec, _), = run_cases([case])
    rec = rec.reshape(-1, case.width)
    P, geo, dt = case.wheel_params, np.ascontiguousarray(case.geometry[:, :3]), case.dt_s
    hold = np.zeros(1, np.int64)
    mdl = (P, geo, case.inv_mass, case.n_body, hold)
    n = case.y0.size
    ws = (np.empty((I.WS_ROWS, n)), np.empty((2, 1, N_AUX)))
    om = 2 * math.pi * f_hz
    u, w = (lambda t: -amp * math.sin(om * t)), (lambda t: -amp * om * math.cos(om * t))  # the kernel's sine
    rhs = make_rhs(case)
    steps = np.flatnonzero(np.diff(rec[:, 11]))
    assert len(steps) > 30 and set(rec[steps + 1, 11]) == {L.MODE_SHUNT, L.MODE_CHARGING}  # both ways
    miss = []
    for r in steps:
        x = np.array([rec[r, 0], rec[r, 1], rec[r, 3], rec[r, 4], case.y0[4]])
        t0 = r * dt
        uu = np.array([[u(t0)], [w(t0)], [u(t0 + dt / 2)], [w(t0 + dt / 2)], [u(t0 + dt)], [w(t0 + dt)]])
        y = np.empty(n)
        I._located(x, uu, dt, mdl, y, ws)
        ref = solve_ivp(rhs, (t0, t0 + dt), x, method="DOP853", rtol=1e-13, atol=1e-15).y[:, -1]
        miss.append(max(abs(y[1] - ref[1]), abs(y[3] - ref[3])))
    assert max(miss) < 1e-7, (steps[int(np.argmax(miss))], max(miss))


def test_the_switch_search_s_seed_is_the_root_of_the_cubic_through_both_ends():
    # a cubic is its own Hermite interpolant: given its values and slopes at 0 and 1, the seed must be its root in
    # (0, 1) and the slope there, also where Newton from the chord would leave [0, 1] (steep ends, a flat middle)
    from regen_suspension.integrator import _hermite_root

    rng = np.random.default_rng(7)
    checked = 0
    for _ in range(200):
        r = rng.uniform(0.02, 0.98)
        p, q = rng.uniform(-3.0, 3.0, 2)
        if 0.0 <= p <= 1.0 or 0.0 <= q <= 1.0:
            continue  # one root in (0, 1) only
        k = rng.choice([-1.0, 1.0]) * 10 ** rng.uniform(-3, 2)
        c = np.polynomial.Polynomial.fromroots([r, p, q]) * k
        dc = c.deriv()
        t, slope = _hermite_root(c(0.0), c(1.0), dc(0.0), dc(1.0))
        assert abs(t - r) < 1e-12 and slope == pytest.approx(dc(r), rel=1e-9, abs=1e-12 * abs(k)), (r, p, q)
        checked += 1
    assert checked > 50


def test_a_last_bit_change_of_the_road_moves_a_voltage_switched_case_by_round_off_only():
    # the voltage-switched policy switches hundreds of times on a road; where a switch fell once hung on the last
    # bit (the search could stop on the switch velocity, above), and a 1e-15 change of the road moved this case's
    # tracking error by 3.1e-5. Bound 1e-11: round-off grows through the run's located switches, measured 7e-15
    d = rs.regenerative("continuous_symmetric", "voltage_switched")
    runs = pd.DataFrame([rs.simulate(rs.city_road(road_factor=1.0 + k * 1e-15, length_m=300), d, 30.0).metrics()
                         for k in range(3)])
    assert runs["charging_fraction"].min() > 0.05  # it does switch
    spread = ((runs.max() - runs.min()) / runs.abs().max()).dropna()
    assert len(spread) > 20 and spread.max() < 1e-11, spread.sort_values().tail(3)


def test_one_linear_model_the_quarter_car_is_its_one_wheel_case():
    # the quarter car's state space is the general one with one body coordinate over one wheel:
    # its A written out from (2.3.1)/(2.3.2), entry by entry, and the vehicle path's step rule the same
    from regen_suspension import linear_model as linear

    v = rs.thesis_vehicle()
    c = 1300.0
    ms, mu, ks, kt, ct = v.ms_kg, v.mu_kg, v.ks_n_per_m, v.kt_n_per_m, v.ct_ns_per_m
    a_ref = np.array([[0.0, 1.0, 0.0, 0.0], [-ks / ms, -c / ms, ks / ms, c / ms], [0.0, 0.0, 0.0, 1.0],
                      [ks / mu, c / mu, -(ks + kt) / mu, -(c + ct) / mu]])
    a, bd, bv = linear.state_matrices(v, c)
    assert np.array_equal(a, a_ref)
    assert np.array_equal(bd[:, 0], [0.0, 0.0, 0.0, kt / mu]) and np.array_equal(bv[:, 0], [0.0, 0.0, 0.0, ct / mu])
    # a half car with a = b and dynamic index 1 is two uncoupled quarter cars (one per axle): its
    # eigenvalues are a corner's, each twice, to the eigensolver's round-off (1e-9 relative)
    half = rs.vehicles.thesis_car("half", a_m=1.3, b_m=1.3)
    half = replace(half, pitch_inertia_kgm2=half.body_mass_kg * 1.3 * 1.3)
    corner = np.linalg.eigvals(linear.state_matrices(half.corners()[0], c)[0])
    both = np.linalg.eigvals(linear.state_matrices(half, c)[0])
    for part in (np.real, np.imag):  # sorted separately: equal values split by round-off would reorder pairs
        assert np.allclose(np.sort(part(both)), np.sort(part(np.repeat(corner, 2))), rtol=1e-9)
    assert rs.linear_frequency_response is linear.transmissibility


def test_geometry_bounce_column_must_be_one():
    # evaluate_body and the unrolled kernels take every wheel's bounce coefficient as 1 (no multiplication):
    # a Case that says otherwise is refused by name, not integrated with the wrong coupling
    from dataclasses import replace

    case = prepare_case(rs.SineRoad(0.01, 1.0), rs.conventional(), None, 1.0)
    bad = case.geometry.copy()
    bad[0, 0] = 0.5
    with pytest.raises(rs.ParameterError, match=r"geometry\[:, 0\] = \[0.5\]: must be 1"):
        replace(case, geometry=bad)
    assert replace(case, geometry=case.geometry.copy()).geometry[0, 0] == 1.0
