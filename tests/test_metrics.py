"""Metric definitions on signals with known answers."""
import math

import numpy as np
import pytest

import regen_suspension as rs
from regen_suspension.metrics import (half_peak_to_peak, positive_time_fraction, refined_extreme, switch_aware_mean,
                                      weighted_rms, welch_psd, wk_weighting)


def test_refined_peak_of_a_sampled_sine():
    t = np.arange(0, 1, 1e-2) + (0.25 / 1.3) % 1e-2 + 5e-3  # samples straddle the crest by half a step
    x = 3.0 * np.sin(2 * np.pi * 1.3 * t)
    raw = x.max()
    # parabolic refinement: error (w dt)^4-small instead of the raw (w dt)^2/8 ~ 3e-3 relative
    assert abs(refined_extreme(x) - 3.0) < 1e-4 * 3.0 < abs(raw - 3.0)
    assert half_peak_to_peak(x + 7.0) == pytest.approx(3.0, rel=1e-4)


def test_positive_time_fraction_uses_sub_sample_crossings():
    t = np.linspace(0, 1, 101)  # dt = 0.01
    m = np.sin(2 * np.pi * t) + 0.5  # > 0 for 2/3 of the period
    exact = 2.0 / 3.0
    assert positive_time_fraction(m) == pytest.approx(exact, abs=2e-4)  # counting would be off by ~1e-2
    assert abs(np.mean(m[:-1] > 0) - exact) > 2e-3


def test_switch_aware_mean_of_a_gated_signal():
    # a signal that is 2 while "charging" and 0 otherwise, with the switch at 40 % of interval 1
    x = np.array([0.0, 0.0, 2.0, 2.0])
    charging = np.array([False, False, True, True])
    theta = np.array([0.0, 0.6, 1.0])
    # exact time mean: (0 + 0.6 * 2 + 2) / 3; the trapezoid rule would give (0 + 1 + 2) / 3
    assert switch_aware_mean(x, theta, charging, zero_in_shunt=True) == pytest.approx((1.2 + 2.0) / 3, rel=1e-14)


def test_charging_fraction_sees_a_shunt_band_crossed_within_one_step():
    """At 9 Hz Zdot crosses the +-0.059 m/s shunt band of the symmetric law in about one 1 ms step."""
    road, d = rs.SineRoad(0.01, 9.0), rs.regenerative("continuous_symmetric")
    coarse = rs.simulate(road, d, None, 20.0, dt_s=1e-3).metrics()["charging_fraction"]
    fine = rs.simulate(road, d, None, 20.0, dt_s=6.25e-5)
    counted = np.mean(fine.window(fine.t[-1] - 2.0)["mode"] == 1)  # counting is fine at 16 samples per ms
    # 2e-4: counting at 62.5 us resolves each of the 36 switches per 2 s window to ~1/3 sample
    assert coarse == pytest.approx(counted, abs=2e-4)


def test_wk_weighting_shape():
    f = np.array([0.01, 0.1, 5.0, 6.3, 50.0, 1000.0])
    w = wk_weighting(f)
    assert w[0] < 1e-3 and w[1] < 0.1  # band limited below 0.4 Hz
    assert 0.9 < w[2] < 1.1 and 0.9 < w[3] < 1.1  # near unity where humans are most sensitive (4-8 Hz)
    assert w[4] == pytest.approx(12.5 / 50.0, rel=0.25)  # ~ 1/f above the a-v transition at 12.5 Hz
    assert w[5] < 0.01


@pytest.mark.parametrize("freq", [0.8, 2.0, 6.0, 20.0])
def test_weighted_rms_of_a_sine_is_amplitude_times_weight(freq):
    dt = 1e-3
    t = np.arange(0, 50, dt)
    x = 2.0 * np.sin(2 * np.pi * freq * t)
    # Parseval: RMS of the weighted sine = |Wk(f)| A / sqrt 2; a whole number of periods -> no leakage
    assert weighted_rms(x, dt) == pytest.approx(wk_weighting(freq) * 2.0 / math.sqrt(2), rel=2e-3)


def test_welch_psd_integrates_to_variance():
    rng = np.random.default_rng(0)
    x = rng.standard_normal(200_000)
    f, p = welch_psd(x, 1e-3, 0.5)
    assert np.trapezoid(p, f) == pytest.approx(np.var(x), rel=0.02)  # white noise, 2 % for estimation scatter


def test_dlc_definition(city):
    run = rs.simulate(city, rs.conventional(), 50.0, 30.0)
    m = run.metrics()
    w = run.window(2.0)
    assert m["dlc"] == pytest.approx(np.sqrt(np.mean(w["tyre_dyn_n"] ** 2)) / rs.thesis_vehicle().static_tyre_load_n,
                                     rel=1e-12)


def test_efficiency_and_energy_per_km(city):
    run = rs.simulate(city, rs.regenerative("continuous_symmetric"), 40.0, 30.0)
    m = run.metrics()
    assert 0 < m["efficiency_mean"] < 1 and 0 < m["efficiency_rms"] < 1
    assert m["mean_pog_w"] == pytest.approx(m["mean_pod_w"], rel=1e-12)
    # Wh/km = W x (h per km) = mean POB / speed(km/h)
    assert m["energy_wh_per_km"] == pytest.approx(m["mean_pob_w"] / 40.0, rel=1e-12)
    # stored at the rated 12 V: two thirds of the thesis's POB at 18 V (switch-aware means, linear in |i|)
    assert m["energy_rated_wh_per_km"] == pytest.approx(m["energy_wh_per_km"] * 12.0 / 18.0, rel=1e-12)
    total = m["mean_por_w"] + m["mean_pdiode_w"] + m["mean_prb_w"] + m["mean_pob_w"]
    assert total == pytest.approx(m["mean_pog_w"], rel=1e-9)
