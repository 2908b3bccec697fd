"""Damper laws (2.2.1), (2.4.24), (2.4.25)."""
import math

import numpy as np
import pytest

import regen_suspension as rs


def test_piecewise_continuous_at_knees():
    law = rs.PiecewiseLinearLaw()
    for knee in (law.a1_mps, law.a2_mps):
        left, right = law.force(knee - 1e-9), law.force(knee + 1e-9)
        # a jump would be O(100 N) (the printed branch jumps by 2 C4 a2 = -199.9 N); 1e-9 m/s
        # either side the continuous law moves by at most C_max * 2e-9 < 1e-5 N
        assert abs(left - right) < 1e-5
    assert law.force(0.0) == 0.0


def test_knee_forces_are_saturation_levels_of_2_4_24():
    law = rs.PiecewiseLinearLaw()
    fc, fr = law.knee_forces_n
    asym = rs.ContinuousAsymmetricLaw()
    assert fc == pytest.approx(asym.fc_n, abs=5e-3)  # 78.41 N printed to 2 decimals
    assert -fr == pytest.approx(asym.fr_n, abs=5e-2)  # 594.3 N printed to 1 decimal


def test_piecewise_slopes():
    law = rs.PiecewiseLinearLaw()
    z = np.array([0.05, 0.5, -0.1, -0.5])
    f = law.force(z)
    assert f[0] == pytest.approx(514.5 * 0.05)
    assert f[1] == pytest.approx(514.5 * 0.1524 + 176.75 * (0.5 - 0.1524))
    assert f[2] == pytest.approx(2747.5 * -0.1)
    assert f[3] == pytest.approx(2747.5 * -0.2163 + 462.0 * (-0.5 + 0.2163))


@pytest.mark.parametrize("law, sign, f_n, slope", [
    (rs.ContinuousAsymmetricLaw(), 1.0, 78.41, 2.15),   # (2.4.24), compression
    (rs.ContinuousAsymmetricLaw(), -1.0, 594.3, 0.7),   # (2.4.24), rebound
    (rs.ContinuousSymmetricLaw(), 1.0, 336.355, 0.34),  # (2.4.25)
    (rs.ContinuousSymmetricLaw(), -1.0, 336.355, 0.34),
])
def test_continuous_laws_saturate_then_rise_linearly(law, sign, f_n, slope):
    # tanh(k Z/2) is within 1e-4 of 1 once k |Z| / 2 > 5; beyond that F = F_n (1 + b |Z|)
    z = sign * np.array([1.0, 2.0, 4.0])
    assert np.allclose(law.force(z), sign * f_n * (1 + slope * np.abs(z)), rtol=1e-4)


def test_tanh_form_equals_printed_exponential_form():
    law = rs.ContinuousAsymmetricLaw()
    z = np.linspace(-2, 2, 101)
    printed = np.where(z >= 0, 78.41 * (1 - np.exp(-12 * z)) / (1 + np.exp(-12 * z)) * (1 + 2.15 * z),
                       594.3 * (1 - np.exp(-11 * z)) / (1 + np.exp(-11 * z)) * (1 + 0.7 * np.abs(z)))
    assert np.allclose(law.force(z), printed, rtol=1e-12, atol=1e-12)


def test_symmetric_law_is_odd():
    law = rs.ContinuousSymmetricLaw()
    z = np.linspace(0, 3, 301)
    assert np.allclose(law.force(-z), -law.force(z), rtol=0, atol=1e-12)


def test_symmetric_law_is_mean_of_asymmetric():
    # erratum E9: (78.41 + 594.3)/2, not the printed 594.2
    assert rs.ContinuousSymmetricLaw().f_n == pytest.approx((78.41 + 594.3) / 2, rel=1e-12)


def test_secant_is_force_over_velocity_and_finite_at_zero():
    for law in (rs.PiecewiseLinearLaw(), rs.ContinuousAsymmetricLaw(), rs.ContinuousSymmetricLaw()):
        z = np.array([-1.0, -0.1, -1e-3, 1e-3, 0.1, 1.0])
        assert np.allclose(law.secant(z), law.force(z) / z, rtol=1e-10)
        assert math.isfinite(law.secant(0.0)) and law.secant(0.0) > 0


def test_damper_names():
    for name in ("conventional", "discontinuous_asymmetric", "continuous_asymmetric", "continuous_symmetric"):
        assert rs.damper(name).name == name
    with pytest.raises(rs.ParameterError, match="damper = 'bogus'"):
        rs.damper("bogus")


def test_the_laws_tanh_is_the_c_librarys_to_a_few_ulp_compiled_and_plain():
    """dampers._tanh (the (2.4.24)/(2.4.25) laws' tanh, faster than the C library's when compiled): within
    5e-16 of math.tanh relative (2.3 ulp: the rounding of (1 - e) / (1 + e), whose numerator loses up to
    two bits near |x| = 1/8; the series below it is exact to 1e-17), odd, and +-1 far out, in the plain
    function and its compiled twin alike."""
    from regen_suspension import dampers
    from regen_suspension._twins import JIT

    x = np.concatenate([np.linspace(-25.0, 25.0, 100_000), np.geomspace(1e-12, 0.5, 20_001), [0.125, 19.1]])  # no 0
    want = np.array([math.tanh(v) for v in x])
    for fn in (dampers._tanh, JIT["_tanh"]):
        got = np.array([fn(v) for v in x])
        assert np.max(np.abs(got - want) / np.abs(want)) < 5e-16
        assert all(fn(-v) == -fn(v) for v in x[::97])
        assert fn(30.0) == 1.0 and fn(-30.0) == -1.0 and fn(0.0) == 0.0 and math.isnan(fn(math.nan))
