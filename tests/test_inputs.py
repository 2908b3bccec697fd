"""Bad input gets a clear error: the parameter, the value and what is allowed."""
import math

import numpy as np
import pytest

import regen_suspension as rs

CASES = [
    (lambda: rs.VehicleParams(ms_kg=0.0), ["ms_kg", "0", "> 0"]),
    (lambda: rs.VehicleParams(mu_kg=-40.0), ["mu_kg", "-40", "> 0"]),
    (lambda: rs.VehicleParams(ks_n_per_m=-1.0), ["ks_n_per_m", "-1", "> 0"]),
    (lambda: rs.VehicleParams(kt_n_per_m=0.0), ["kt_n_per_m", "0", "> 0"]),
    (lambda: rs.VehicleParams(ct_ns_per_m=-5.0), ["ct_ns_per_m", "-5", ">= 0"]),
    (lambda: rs.VehicleParams(ms_kg=math.nan), ["ms_kg", "nan", "finite"]),
    (lambda: rs.VehicleParams(ms_kg="heavy"), ["ms_kg", "'heavy'", "real number"]),
    (lambda: rs.GeneratorParams(coil_resistance_ohm=0.0), ["coil_resistance_ohm", "0", "> 0"]),
    (lambda: rs.GeneratorParams(flux_density_t=math.inf), ["flux_density_t", "inf", "finite"]),
    (lambda: rs.CircuitParams(battery_resistance_ohm=-2.0), ["battery_resistance_ohm", "-2", ">= 0"]),
    (lambda: rs.fixed_re(-10.0), ["re_ohm", "-10", ">= 0"]),
    (lambda: rs.regenerative("continuous_asymmetric", policy="greedy"), ["policy", "'greedy'", "feasible"]),
    (lambda: rs.simulate(rs.city_road(), rs.conventional(), 0.0), ["speed_kmh", "0", "> 0"]),
    (lambda: rs.simulate(rs.city_road(), rs.conventional(), -30.0), ["speed_kmh", "-30", "> 0"]),
    (lambda: rs.simulate(rs.city_road(), rs.conventional(), None), ["speed_kmh", "None", "> 0"]),
    (lambda: rs.simulate(rs.city_road(), rs.conventional(), math.nan), ["speed_kmh", "nan", "finite"]),
    (lambda: rs.simulate(rs.SineRoad(0.01, 200.0), rs.conventional(), dt_s=1e-3), ["200", "dt_s = 0.001", "<= 1/(10 dt_s) = 100"]),
    (lambda: rs.simulate(rs.SineRoad(0.01, 1.0), rs.conventional(), dt_s=0.05), ["dt_s = 0.05", "fastest mode", "<= 0.5/|lambda|"]),
    (lambda: rs.SineRoad(0.01, -1.0), ["frequency_hz", "-1", "> 0"]),
    (lambda: rs.SineRoad(0.0, 1.0), ["amplitude_m", "0", "> 0"]),
    (lambda: rs.RandomRoad(length_m=50.0), ["length_m", "50", ">= 1/n_min_cpm"]),
    (lambda: rs.RandomRoad(seed=-1), ["seed", "-1", "integer >= 0"]),
    (lambda: rs.simulate(rs.city_road(length_m=200.0), rs.conventional(), 50.0, 60.0), ["duration", "more than the road length_m = 200"]),
    (lambda: rs.sine_sweep([1.0, -2.0]), ["freqs_hz", "-2", "> 0"]),
    (lambda: rs.speed_sweep([10.0, 0.0], rs.city_road(length_m=200), "conventional"), ["speeds_kmh", "0", "> 0"]),
    (lambda: rs.damper("magic"), ["damper", "'magic'", "conventional"]),
    (lambda: rs.simulate(rs.city_road(), rs.conventional(), speed_kmh="50"), ["speed_kmh", "'50'", "number, not a string"]),
    (lambda: rs.simulate(rs.SineRoad(0.01, 1.0), rs.conventional(), duration_s="2"), ["duration_s", "'2'", "not a string"]),
    (lambda: rs.simulate(rs.conventional(), rs.city_road(), speed_kmh=50), ["road = Damper 'conventional'", "must be a road",
                                                                            "swapped"]),
    (lambda: rs.simulate(rs.city_road(), 42, speed_kmh=50), ["damper = 42", "Damper or one of the names", "fixed_re"]),
    (lambda: rs.simulate(rs.city_road(), "magic", speed_kmh=50), ["damper", "'magic'", "conventional"]),
    (lambda: rs.vehicle_preset("thesis_car", "half", wheelbase=2.6), ["unknown field(s) ['wheelbase']", "'a_m'", "'b_m'",
                                                                        "a_m + b_m"]),
    (lambda: rs.simulate(rs.city_road(), ["conventional", 3], 50, vehicle=rs.vehicle_preset("thesis_car", "half")),
     ["damper = 3", "Damper or one of the names"]),
]


@pytest.mark.parametrize("make, words", CASES, ids=[w[0] for _, w in CASES])
def test_bad_input_names_parameter_value_and_allowed(make, words):
    with pytest.raises(rs.ParameterError) as exc:
        make()
    msg = str(exc.value)
    for w in words:
        assert w in msg, f"{w!r} missing from: {msg}"


def test_absurd_input_frequency_fails_at_once_and_small():
    # a 1 MHz sine once ran for a minute and took 22 GB; now it is refused before anything is allocated
    import tracemalloc

    tracemalloc.start()
    with pytest.raises(rs.ParameterError) as exc:
        rs.simulate(rs.SineRoad(0.01, 1e6), rs.conventional())
    peak = tracemalloc.get_traced_memory()[1]
    tracemalloc.stop()
    assert "1e+06 Hz" in str(exc.value) and "max_input_hz = 500" in str(exc.value)
    assert peak < 50e6  # bytes; nothing of the case's size (22 GB) was allocated


def test_a_case_too_large_for_memory_is_refused_with_the_numbers():
    import tracemalloc

    tracemalloc.start()
    with pytest.raises(rs.ParameterError) as exc:
        rs.simulate(rs.SineRoad(0.01, 1.0), rs.conventional(), duration_s=1e6)
    peak = tracemalloc.get_traced_memory()[1]
    tracemalloc.stop()
    msg = str(exc.value)
    assert "max_memory_mb = 2000" in msg and "1,000,000,000 steps" in msg and "MB" in msg
    assert peak < 50e6
    # the limit is a parameter of the call: the same case recorded sparsely fits
    run = rs.simulate(rs.SineRoad(0.01, 1.0), rs.conventional(), duration_s=30.0, max_memory_mb=5.0, stride=10)
    assert run.t[-1] == pytest.approx(30.0)
    with pytest.raises(rs.ParameterError, match="max_memory_mb = 1"):
        rs.simulate(rs.SineRoad(0.01, 1.0), rs.conventional(), duration_s=30.0, max_memory_mb=1.0)


def test_a_fast_random_road_is_refused_by_its_band_edge():
    # 10 cycles/m at 200 km/h is 555.6 Hz
    with pytest.raises(rs.ParameterError, match="555.6 Hz"):
        rs.simulate(rs.city_road(), rs.conventional(), 200.0)
    assert rs.simulate(rs.city_road(length_m=400.0), rs.conventional(), 180.0, 5.0).t[-1] == pytest.approx(5.0, abs=1e-3)


def test_parameter_factories_take_field_changes_alike():
    assert rs.thesis_vehicle(ms_kg=300.0).ms_kg == 300.0
    assert rs.thesis_generator(flux_density_t=0.8).flux_density_t == 0.8
    assert rs.thesis_circuit(battery_voltage_v=12.0).battery_voltage_v == 12.0
    for make, bad in ((rs.thesis_vehicle, "ms"), (rs.thesis_generator, "b_t"), (rs.thesis_circuit, "eb")):
        with pytest.raises(rs.ParameterError, match=rf"unknown parameter\(s\) \['{bad}'\]; the fields are"):
            make(**{bad: 1.0})
    with pytest.raises(rs.ParameterError, match="ms_kg"):
        rs.thesis_vehicle(ms_kg=-1.0)


def test_make_rhs_checks_the_state_length():
    f = rs.make_rhs(rs.pack_params(damper=rs.conventional()), *rs.SineRoad(0.01, 1.0).functions())
    with pytest.raises(rs.ParameterError, match=r"y has 4 entries: the state is 5 entries, \[xs_m, vs_mps, xu_m, vu_mps, i_a\]"):
        f(0.0, [0.0, 0.0, 0.0, 0.0])
    assert len(f(0.0, [0.0] * 5)) == 5
    with pytest.raises(rs.ParameterError, match="pack_params"):
        rs.make_rhs(np.zeros(3), *rs.SineRoad(0.01, 1.0).functions())


def test_a_damper_by_name_is_the_damper_of_that_name():
    road = rs.SineRoad(0.01, 1.5)
    for name in ("conventional", "continuous_symmetric", "linear"):
        by_name = rs.simulate(road, name, duration_s=3.0).metrics()
        by_object = rs.simulate(road, rs.damper(name), duration_s=3.0).metrics()
        assert by_name.equals(by_object), name
    car = rs.vehicle_preset("thesis_car", "half")
    assert rs.simulate(road, "conventional", 50.0, 3.0, vehicle=car).metrics().equals(
        rs.simulate(road, rs.conventional(), 50.0, 3.0, vehicle=car).metrics())


def test_a_profile_in_millimetres_read_as_metres_is_refused(tmp_path):
    x = np.arange(0.0, 100.0, 0.05)
    h_m = 0.01 * np.sin(2 * np.pi * x / 5.0)  # 1 cm waves 5 m long: RMS slope 0.009
    for name, h in (("elevation_m", 1000.0 * h_m), ("elevation_mm", 1000.0 * h_m), ("elevation_m", h_m)):
        f = tmp_path / f"{name}.csv"
        np.savetxt(f, np.c_[x, h], delimiter=",", header=f"distance_m,{name}", comments="")
        if name == "elevation_m" and h is not h_m:
            with pytest.raises(rs.ProfileError, match=r"RMS slope of 8.88 m/m.*millimetres.*elevation_mm"):
                rs.read_profile_csv(f)
        else:  # the same numbers named in millimetres, or the profile in metres: read, and equal
            # savetxt keeps 18 digits and mm -> m is one division: round-off only
            assert np.allclose(rs.read_profile_csv(f, detrend=False).elevation_m, h_m, atol=1e-12)
