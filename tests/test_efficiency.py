"""The RMS efficiency of a Gaussian relative velocity (regen_suspension.efficiency)."""
import math

import numpy as np
import pytest

import regen_suspension as rs
from regen_suspension import dampers as D
from regen_suspension import efficiency as EF


def test_quadrature_meets_the_closed_form_of_a_linear_law():
    law = rs.regenerative("continuous_asymmetric", law=D.LinearLaw(1500.0))
    sig = np.array([0.02, 0.05, 0.1, 0.3, 1.0])
    q = EF.gaussian_rms_efficiency(sig, law)
    c = EF.linear_rms_efficiency(sig, 1500.0)
    # the trapezoid across the map's jumps at the switch speed: O(grid step) (measured 8e-5 at sigma 0.02)
    assert np.allclose(q, c, rtol=1e-4)
    # the voltage rule charges from E_ch/k; the feasible policy later, where the target can be reached
    g, ci = rs.thesis_generator(), rs.thesis_circuit()
    assert EF.linear_threshold_mps(1500.0, policy="voltage_switched") == pytest.approx(ci.threshold_v / g.motor_constant)
    assert EF.linear_threshold_mps(1500.0) > ci.threshold_v / g.motor_constant


def test_the_shapes_peak_once_where_their_derivative_vanishes():
    for shape in (EF.linear_shape, EF.saturated_shape):
        s_pk, g_pk = EF.shape_peak(shape)
        s = np.linspace(0.01, 6.0, 6001)
        g = shape(s)
        assert np.all(g <= g_pk + 1e-12)
        # one maximum: rising before it, falling after it
        assert np.all(np.diff(g[s < s_pk]) > 0) and np.all(np.diff(g[s > s_pk]) < 0)
    # and the bounded search found the stationary point: the central difference vanishes there
    s_pk, _ = EF.shape_peak(EF.linear_shape)
    assert abs(EF.linear_shape(s_pk + 1e-5) - EF.linear_shape(s_pk - 1e-5)) < 1e-9


def test_own_samples_of_a_gaussian_meet_the_quadrature():
    rng = np.random.default_rng(2008)
    for name in ("continuous_asymmetric", "continuous_symmetric"):
        z = rng.normal(0.0, 0.1, 400_000)
        mc = EF.sample_rms_efficiency(z, name)
        q = EF.gaussian_rms_efficiency(0.1, name)
        # Monte Carlo with 4e5 samples: the RMS of a power ~ Zdot^2 converges as n^-1/2 (measured 0.2 %)
        assert mc == pytest.approx(q, rel=0.01), name


def test_bad_input_names_the_parameter():
    with pytest.raises(rs.ParameterError, match="sigma_mps"):
        EF.gaussian_rms_efficiency(-0.1, "continuous_asymmetric")
    with pytest.raises(rs.ParameterError, match="generator damper"):
        EF.gaussian_rms_efficiency(0.1, "conventional")
    with pytest.raises(rs.ParameterError, match="must be a Damper or one of the names"):
        EF.gaussian_rms_efficiency(0.1, 3.0)
    assert math.isinf(EF.linear_threshold_mps(1e9))  # a target out of reach: never charges


def test_a_kept_efficiency_curve_is_the_computed_one_and_keyed_by_every_input(tmp_path, monkeypatch):
    """``cache=True`` keeps eta(sigma); the same inputs load it, another damper or sigma computes its own."""
    monkeypatch.setenv("REGEN_CACHE_DIR", str(tmp_path))
    sig = np.array([0.05, 0.2])
    fresh = EF.gaussian_rms_efficiency(sig, "continuous_asymmetric")
    kept = EF.gaussian_rms_efficiency(sig, "continuous_asymmetric", cache=True)
    files = list(tmp_path.glob("gaussian-efficiency-*.pkl"))
    assert len(files) == 1 and np.array_equal(kept, fresh)
    stamp = files[0].stat().st_mtime_ns
    assert np.array_equal(EF.gaussian_rms_efficiency(sig, "continuous_asymmetric", cache=True), fresh)
    assert files[0].stat().st_mtime_ns == stamp, "the same inputs load the kept curve"
    other = EF.gaussian_rms_efficiency(sig, "continuous_symmetric", cache=True)
    assert EF.gaussian_rms_efficiency(0.05, "continuous_asymmetric", cache=True) == fresh[0]  # a scalar stays a scalar
    assert len(list(tmp_path.glob("gaussian-efficiency-*.pkl"))) == 3
    assert not np.allclose(other, fresh)
