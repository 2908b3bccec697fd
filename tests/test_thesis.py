"""The thesis table, the errata table and the calibrated city-road stand-in."""
import json
from pathlib import Path

import numpy as np
import pytest

import regen_suspension as rs
from regen_suspension import calibration, thesis
from regen_suspension.roads import data_dir

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def studies():
    return thesis.studies()  # the cached studies the notebooks use (REGEN_RUNS_DIR is a temporary folder)


@pytest.fixture(scope="module")
def table(studies):
    return thesis.comparison_table(studies)


def test_the_prefetched_seed_sweeps_are_the_ones_the_studies_load(tmp_path, monkeypatch):
    """studies() in a second process computes the shape studies' sweeps while the first one computes: they
    are worth it only if they are the sweeps the studies then ask for. On a small study: after the prefetch,
    building the studies writes no speed sweep of its own (every one is loaded), and the loaded sweeps are
    the computed ones."""
    monkeypatch.setenv("REGEN_CACHE_DIR", str(tmp_path))
    kw = dict(speeds_kmh=(30.0,), road_length_m=200.0, seeds=(2008, 2009))
    assert thesis.prefetch_seed_sweeps(("band_level",), ("continuous_symmetric",), **kw) == 2
    files = set(tmp_path.glob("speed-sweep-*.pkl"))
    assert len(files) == 2
    st = thesis.Studies(sine_freqs_hz=(1.0,), stand_in="band_level", dampers=("continuous_symmetric",),
                        with_car=False, **kw)
    assert set(tmp_path.glob("speed-sweep-*.pkl")) == files
    fresh = rs.speed_sweep([30.0], [st.city.with_(seed=2009), st.offroad.with_(seed=2009)], ["continuous_symmetric"],
                           generator=rs.thesis_generator())
    np.testing.assert_array_equal(st.speed_by_seed.xs(2009, level="seed")["rms_acc_mps2"].to_numpy(),
                                  fresh["rms_acc_mps2"].to_numpy())


def test_every_quoted_number_has_a_workbook_value(table):
    tv = thesis.thesis_values()
    assert list(table.index) == list(tv.index)
    assert table["thesis_value"].notna().all()
    # a crossover that never happens in 10-80 km/h is a result (NaN), every other value is a number
    crossover = table.index.str.contains("crossover")
    assert np.isfinite(table.loc[~crossover, "workbook_value"].astype(float)).all()
    assert set(table["kind"]) <= {"model", "consistency", "calibration", "road", "literature"}


def test_calibration_rows_are_the_stored_fit(table):
    # the four calibration rows are the ensemble means the fit stored, from the same runs: round-off (1e-9)
    stored = json.loads((data_dir() / "city_road_standin.json").read_text())
    for t in stored["targets"]:
        assert table.loc[t["id"], "kind"] == "calibration"
        assert table.loc[t["id"], "workbook_value"] == pytest.approx(t["ensemble_mean"], rel=1e-9), t["id"]
    # every road row carries its interval and says which road it used
    road_rows = table["kind"].isin(["road", "calibration"])
    assert (table.loc[road_rows, "road"].str.contains("two-slope stand-in, mean of 8 seeds")).all()
    assert (table.loc[road_rows & table["workbook_value"].notna(), "ci95_low"].notna()).all()


def test_verdict_follows_the_rule(table):
    within = table["rel_diff"].abs() <= 0.10
    inside = (table["ci95_low"] <= table["thesis_value"]) & (table["thesis_value"] <= table["ci95_high"])
    in_range = table["in_range"] == 1.0
    assert (table["agrees"] == (within | inside | in_range)).all()
    # a row that does not agree but whose thesis value lies between the roads that meet the calibration
    shape = ~table["agrees"] & (table["shape_low"] <= table["thesis_value"]) & (table["thesis_value"] <= table["shape_high"])
    assert (table["verdict"].str.startswith("within the road-shape range") == shape).all()
    assert table["verdict"].str.match("agrees|differs|within the road-shape range").all()
    # every row that differs names a tested cause (a notebook's tested cell, an erratum) or says none is established
    differs = table.loc[table["verdict"].str.startswith("differs"), "verdict"]
    assert differs.str.contains(r"tested\)|erratum E\d+|cause not established|converged optimum misses it").all()


def test_road_shape_ranges_span_the_roads_that_meet_the_calibration(table, studies):
    roads = table["kind"].isin(thesis.SHAPE_KINDS)
    assert table.loc[~roads, "shape_low"].isna().all()
    assert table.loc[roads, "shape_low"].notna().all() and (table.loc[roads, "shape_roads"] != "").all()
    # each road's own value lies in its row's range, and the other road is the band-level one of the calibration
    has = roads & table["workbook_value"].notna()
    assert ((table.loc[has, "shape_low"] <= table.loc[has, "workbook_value"])
            & (table.loc[has, "workbook_value"] <= table.loc[has, "shape_high"])).all()
    band, bumpy = studies.shape_studies
    assert band.stand_in == "band_level" and band.seeds == studies.seeds
    assert bumpy.stand_in == "bumpy" and bumpy.seeds == studies.seeds
    # the bumpy road meets the four numbers at least as well as the two-slope stand-in (its own test below)
    assert (rs.roads.city_road_fit("bumpy")["rms_log_misfit"]
            <= rs.roads.city_road_fit("two_slope")["optimizer"]["rms_log_misfit"])
    fit = rs.roads.city_road_fit("two_slope")["band_feasibility"]
    # the band-level road meets the four numbers, so it is a road the calibration allows. Its fit is a feasibility
    # search that stopped at its evaluation limit (its stored message says so), not an optimum: what it must show
    # is residuals below the thesis's own quoted precision (half a unit of the last digit, 0.34-1.4 %), which
    # more evaluations could not improve on in any sense the numbers carry
    precision = np.array([t[6] / t[5] for t in calibration.TARGETS])
    assert np.all(np.abs(np.expm1(fit["log_residuals"])) < precision), fit["log_residuals"]
    assert band.city.psd(0.3) == pytest.approx(
        rs.city_road(stand_in="single_slope").psd(0.3) * fit["levels"][4], rel=1e-12)


def test_model_rows_against_thesis(table):
    # natural frequencies: the thesis reads "around 1.25 and 9 Hz" off its plots; 5 % is that reading
    for i in ("fn_body_hz", "fn_wheel_hz", "peak_acc_freq_hz"):
        assert abs(table.loc[i, "rel_diff"]) < 0.05, i
    assert abs(table.loc["knee_force_comp_n", "rel_diff"]) < 1e-4 and abs(table.loc["knee_force_reb_n", "rel_diff"]) < 1e-4


def test_stored_calibration_is_reproduced_by_its_road():
    stored = json.loads((data_dir() / "city_road_standin.json").read_text())
    theta = [np.log(stored["gd_n0_m3"]), stored["waviness"], stored["waviness_high"], np.log(stored["break_cpm"])]
    fresh = calibration.target_values(theta, stored["ensemble_seeds"])
    # the same road, seeds and integrator: the stored per-seed targets come back to round-off
    for q, t in enumerate(stored["targets"]):
        assert np.allclose(fresh[:, q], t["per_seed"], rtol=1e-9), t["id"]
        assert t["ensemble_mean"] == pytest.approx(fresh[:, q].mean(), rel=1e-9)
    assert len(stored["ensemble_seeds"]) >= 8
    assert stored["iso8608_class"] == rs.roads.iso8608_class_of(stored["gd_n0_m3"])
    assert "NOT measured data" in stored["description"]
    ident = stored["identifiability"]
    assert np.isfinite(ident["condition_number"]) and len(ident["singular_values"]) == 4
    # the road is the one city_road() builds
    city = rs.city_road()
    assert city.two_slope and city.break_cpm == stored["break_cpm"] and city.waviness_high == stored["waviness_high"]


def test_stored_calibration_is_a_converged_optimum():
    stored = json.loads((data_dir() / "city_road_standin.json").read_text())
    opt = stored["optimizer"]
    theta = [np.log(stored["gd_n0_m3"]), stored["waviness"], stored["waviness_high"], np.log(stored["break_cpm"])]
    # stopped by one of its own tolerances, not by the evaluation limit (status 0)
    assert opt["success"] and opt["status"] in (1, 2, 3, 4), opt["message"]
    # first-order optimality, recomputed from the stored Jacobian and residuals: the residual is orthogonal to
    # every parameter's direction (cosine below GRADIENT_COSINE_TOL), and no bound holds the point
    pg = calibration.projected_gradient(opt["jacobian"], opt["log_residuals"], theta)
    assert pg["max_cosine"] < calibration.GRADIENT_COSINE_TOL and opt["converged"]
    # a bound that holds the point is explained: the fit continued with it moved out (bound_checks, converged)
    # says what it costs, and the record says why the bound stays (the physical reason of BOUNDS_WHY)
    checks = {c["bound"]: c for c in stored["bound_checks"]}
    assert set(checks) == set(pg["active_bounds"])
    explained = {e["bound"]: e for e in opt["active_bounds_explained"]}
    assert set(explained) == set(checks)
    for name, c in checks.items():
        assert c["status"] in (1, 2, 3, 4), c["message"]
        e = explained[name]
        assert e["kept_because"] == calibration.BOUNDS_WHY[name.split()[0]]
        assert e["rms_log_misfit_lifted"] == c["rms_log_misfit"] and e["rms_log_misfit_at_bound"] == opt["rms_log_misfit"]
        # lifting a bound can only help a converged search (else the box was not what held the point)
        assert c["rms_log_misfit"] <= opt["rms_log_misfit"] + 1e-9
    # the stored residuals are the stored targets' (the same deterministic evaluation: to round-off)
    assert np.allclose(opt["log_residuals"], [t["log_residual"] for t in stored["targets"]], rtol=0, atol=1e-12)
    # a global search: several starts, and the stored point is the best end point of all of them
    starts = opt["starts"]
    assert len(starts) >= 8 and sum("refined" in r for r in starts) >= 2
    ends = [r["rms_log_misfit"] for r in starts] + [r["refined"]["rms_log_misfit"] for r in starts if "refined" in r]
    assert opt["rms_log_misfit"] <= min(ends) + 1e-12
    # the break profile, stored: no break held elsewhere fits better; 1e-4 of RMS log misfit (0.01 % of the
    # targets) is far above the optimiser's own tolerance (ftol 1e-8 of the cost)
    prof = stored["break_profile"]
    assert len(prof) >= 5 and min(r["rms_log_misfit"] for r in prof) >= opt["rms_log_misfit"] - 1e-4
    # every profile point converged: a point stopped at its step limit gives only an upper bound of its misfit
    assert all(r["converged"] and r["status"] in (1, 2, 3, 4) for r in prof), [r["break_cpm"] for r in prof
                                                                               if not r["converged"]]
    for p, (lo, hi) in opt["bounds"].items():
        assert [lo, hi] == [calibration.BOUNDS[0][calibration.PARAMS.index(p)],
                            calibration.BOUNDS[1][calibration.PARAMS.index(p)]] and p in opt["bounds_why"]


def test_the_bumpy_road_is_a_converged_fit_from_every_start_and_its_road_reproduces_it():
    stored = rs.roads.city_road_fit("bumpy")
    opt = stored["optimizer"]
    assert opt["success"] and opt["status"] in (1, 2, 3, 4) and opt["converged"], opt["message"]
    x = [np.log(stored["gd_n0_m3"]), stored["bump_share"]]
    assert np.allclose(opt["x"], x, rtol=1e-12)
    pg = calibration.projected_gradient(opt["jacobian"], opt["log_residuals"], x, bounds=calibration.BUMPY_BOUNDS,
                                        names=calibration.BUMPY_PARAMS)
    # first-order optimality from the stored Jacobian; no bound holds the point (both parameters interior)
    assert pg["max_cosine"] < calibration.GRADIENT_COSINE_TOL and pg["active_bounds"] == []
    # every start converged, to the same misfit: 1e-4 of RMS log misfit is 0.01 % of the targets, far above the
    # optimiser's tolerance (ftol 1e-8 of the cost) and far below the 0.3 % the targets are quoted to
    starts = opt["starts"]
    assert len(starts) >= 2 and all(r["converged"] for r in starts)
    assert max(r["rms_log_misfit"] for r in starts) - min(r["rms_log_misfit"] for r in starts) < 1e-4
    # the road city_road(stand_in="bumpy") builds gives the stored per-seed targets back (one seed, four cases)
    sd = stored["ensemble_seeds"][0]
    road = rs.city_road(seed=sd, stand_in="bumpy")
    assert road.bump_share == stored["bump_share"] and road.bump_height_m == pytest.approx(stored["bump_height_m"], rel=1e-12)
    fresh = calibration.ensemble_targets(lambda s, f: rs.city_road(seed=s, stand_in="bumpy").with_(road_factor=f), [sd])
    assert np.allclose(fresh[0], [t["per_seed"][0] for t in stored["targets"]], rtol=1e-9)


def test_an_unconverged_search_leaves_the_stored_fit(monkeypatch, capsys):
    path = data_dir() / "city_road_standin.json"
    before = path.read_bytes()
    fake = {"optimizer": {"converged": False, "message": "The maximum number of function evaluations is exceeded.",
                          "optimality": {"max_cosine": 0.5}}}
    monkeypatch.setattr(calibration, "fit", lambda **kw: fake)
    assert calibration.main(["--no-profile"]) == 1
    assert path.read_bytes() == before
    kept = calibration.runs_dir() / "city_road_standin.unconverged.json"
    assert json.loads(kept.read_text()) == fake
    assert "not converged" in capsys.readouterr().err


def test_projected_gradient_drops_what_a_bound_holds():
    lo, hi = calibration.BOUNDS
    theta = np.array([lo[0], 1.0, 2.0, hi[3]])  # Gd(n0) on its lower bound, n_b on its upper one
    jac = np.eye(4)
    # the gradient J^T r = r pushes Gd(n0) down (outwards: held) and n_b down (inwards: free)
    pg = calibration.projected_gradient(jac, np.array([1.0, 0.0, 0.0, 1.0]), theta)
    assert pg["projected_gradient"] == [0.0, 0.0, 0.0, 1.0] and set(pg["active_bounds"]) == {
        "log_gd_n0 lower", "log_break_cpm upper"}
    assert pg["max_cosine"] == pytest.approx(1.0 / np.sqrt(2.0))
    interior = calibration.projected_gradient(jac, np.zeros(4), np.array([-8.0, 1.0, 2.0, -1.0]))
    assert interior["max_cosine"] == 0.0 and interior["active_bounds"] == []


def test_single_slope_stand_in_is_kept_by_name():
    old = json.loads((data_dir() / "city_road_standin_single_slope.json").read_text())
    road = rs.city_road(stand_in="single_slope")
    assert not road.two_slope and road.waviness == old["waviness"] and "single-slope" in road.name
    # its own calibration: 0.35 and 1.45 m/s^2 on seed 2008. 1e-4: the fit sampled every step (0.45 ms at
    # 80 km/h), the sweep samples at 1 ms (measured 8e-6)
    got = rs.speed_sweep([10.0, 80.0], road, "conventional")["rms_acc_mps2"].to_numpy()
    assert np.allclose(got, [old["achieved_rms_acc_mps2"]["10"], old["achieved_rms_acc_mps2"]["80"]], rtol=1e-4)
    # its ensemble is the two-slope fit's 8 seeds, so the two roads are compared on the same realisations
    assert rs.roads.ensemble_seeds("single_slope") == rs.roads.ensemble_seeds("two_slope")
    with pytest.raises(rs.ParameterError, match="stand_in = 'measured': must be one of"):
        rs.city_road(stand_in="measured")


def test_errata_point_at_existing_tests():
    err = thesis.errata()
    assert err.index.is_unique and len(err) >= 10
    for eid, ref in err["test"].dropna().items():
        for item in ref.split(","):
            path, name = item.strip().split("::")
            text = (ROOT / path).read_text()
            assert f"def {name}(" in text, f"{eid}: {item} not found"


def test_format_table_prints_every_row(table):
    txt = thesis.format_table(table)
    lines = txt.splitlines()
    assert len(lines) == len(table) + 2  # header, one line per row, the count
    assert "pog_offroad_40" in txt and "%" in txt
    # each row shows its verdict, and the last line counts the rows that agree
    for line, (_, r) in zip(lines[1:-1], table.iterrows()):
        within = r.verdict.startswith("within the road-shape range")
        assert ("agrees" in line) == bool(r.agrees) and ("within" in line) == within
        assert ("differs" in line) == (not r.agrees and not within)
    within = int(table["verdict"].str.startswith("within").sum())
    assert lines[-1].startswith(f"{int(table['agrees'].sum())} of {len(table)} rows agree; {within} more within")


def test_thesis_policy_charges_more_and_tracks_worse(studies):
    pol = studies.policy_comparison(speeds_kmh=(10.0, 50.0))
    # for the same state the thesis policy charges in a superset of the feasible policy's states
    assert (pol["charging_fraction_voltage_switched"] > pol["charging_fraction_feasible"]).all()
    # the feasible policy meets the target to round-off; the thesis policy misses it by design
    assert (pol["tracking_rel_feasible"] < 1e-9).all() and (pol["tracking_rel_voltage_switched"] > 1e-3).all()


@pytest.mark.parametrize("model, le_h", [("n2p", 0.1934), ("td_rc", 0.281)])
def test_inductance_models_and_time_constants(studies, model, le_h):
    ind = studies.inductance_study().xs(model)
    g = rs.thesis_generator(inductance=True, inductance_model=model)
    # N^2 P with N = 1400 and P = pi Rave^2 mu0 / Lc = 9.87e-8 H; T_d Rc = 25 ms x 11.24 ohm (to 4 digits)
    assert g.inductance_h == pytest.approx(le_h, rel=5e-4)
    assert (ind["le_h"] == g.inductance_h).all()
    # near the threshold Re -> 0 in charging: tau -> L_e / (Rc + r_b), the largest the loop can have
    tau_max = 1e3 * g.inductance_h / (g.coil_resistance_ohm + rs.thesis_circuit().battery_resistance_ohm)
    assert (ind["tau_charging_max_ms"] <= tau_max + 1e-9).all() and ind.loc[9.0, "tau_charging_max_ms"] > 0.9 * tau_max
    # in shunt tau = L_e c / k^2 with c the damping asked for: small in compression, several ms in rebound,
    # where the law (2.4.24) is stiffer; c never exceeds the law's steepest slope
    k2 = g.motor_constant ** 2
    assert ind.loc[9.0, "tau_shunt_compression_max_ms"] < 1.0 < ind.loc[9.0, "tau_shunt_rebound_max_ms"]
    c_max = rs.ContinuousAsymmetricLaw().max_slope()
    assert ind.loc[9.0, "tau_shunt_rebound_max_ms"] <= 1e3 * g.inductance_h * c_max / k2 + 1e-9
    # the lag matters at wheel hop and not at the body mode, on the force more than on the ride
    assert ind.loc[9.0, "tracking_rel_inductive"] > 3 * ind.loc[1.0, "tracking_rel_inductive"]
    assert (ind["acc_trans_change"].abs() < ind["tracking_rel_inductive"]).all()


def test_inductance_road_effect_is_small_on_ride_and_harvest():
    eff = thesis.inductance_road_effect()
    # the force misses its target by 20-30 % RMS on the city road at 50 km/h ...
    assert (eff["tracking_rel_inductive"] > 0.1).all()
    # ... while ride, road load and harvest move by a few % (measured 3-6 %): the order is the claim
    for col in ("rms_acc_mps2_change", "dlc_change", "mean_pob_w_change"):
        assert (eff[col].abs() < 0.1).all() and (eff[col].abs() > 1e-3).all(), col
    # the larger inductance (T_d Rc) moves every one of them more
    assert (eff.loc["td_rc"].filter(like="_change").abs() > eff.loc["n2p"].filter(like="_change").abs()).all()


def test_comparison_caption_says_it_is_at_the_thesis_parameters(table):
    at_default = thesis.captioned(table, flux_density_t=1.37, road_factor=1.0, seed=2008).caption
    assert "always at the thesis's own parameters" in at_default and "This notebook" not in at_default
    moved = thesis.captioned(table, flux_density_t=1.5, road_factor=2.0, seed=2008).caption
    assert "This notebook's figures use flux_density_t = 1.5, road_factor = 2." in moved
