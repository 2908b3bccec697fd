"""Generator, circuit and the ideal Re controller (2.4.17)-(2.4.23), on many random velocities."""
import math

import numpy as np
import pytest

import regen_suspension as rs
from regen_suspension import _layout as L
from regen_suspension import _twins
from regen_suspension.circuit import damper_force
from regen_suspension.model import pack_params

LAWS = ("discontinuous_asymmetric", "continuous_asymmetric", "continuous_symmetric")


def _eval(p, zd):
    """Force, target, current, Re, mode over an array of velocities (plain-Python core)."""
    rows = np.array([damper_force(float(z), 0.0, p)[:5] for z in zd])
    return rows.T


@pytest.fixture(scope="module")
def velocities():
    rng = np.random.default_rng(7)
    # dense around the charging threshold (0.05 m/s) where the policies differ, plus a wide spread
    return np.concatenate([rng.uniform(-0.2, 0.2, 4000), rng.uniform(-3.0, 3.0, 4000), [0.0]])


def _reachable(p, zd, target):
    k, rc, rb = p[L.K_MOTOR], p[L.RC], p[L.R_B]
    ech = p[L.E_B] + p[L.E_D]
    a = np.abs(k * zd)
    charging_possible = a > ech
    reach = k * (a - ech) >= np.abs(target) * (rc + rb)
    return charging_possible, reach


@pytest.mark.parametrize("name", LAWS)
@pytest.mark.parametrize("policy", ["feasible", "voltage_switched"])
def test_controller_meets_feasible_targets(name, policy, velocities):
    p = pack_params(damper=rs.regenerative(name, policy))
    force, target, cur, re, mode = _eval(p, velocities)
    law_force = rs.regenerative(name).law.force(velocities)
    assert np.array_equal(target, law_force)
    possible, reach = _reachable(p, velocities, target)
    feasible = ~possible | reach if policy == "voltage_switched" else np.ones_like(reach)
    # relative 1e-12: the force is F* where Re is not clamped, else k * i with i from Re (round-off only)
    assert np.allclose(force[feasible], target[feasible], rtol=1e-12, atol=1e-9)


@pytest.mark.parametrize("name", LAWS)
@pytest.mark.parametrize("policy", ["feasible", "voltage_switched"])
@pytest.mark.parametrize("circuit", ["bridge", "converter", "weak coil"])
def test_the_force_is_the_target_exactly_where_re_is_not_clamped(name, policy, circuit, velocities):
    # damper_force returns F* itself wherever the controller's Re is positive: that is an identity of the
    # circuit, not a shortcut, because the current that Re sets gives k i = F* there (to round-off)
    kw = {"converter": {"circuit": rs.converter_circuit()},
          "weak coil": {"generator": rs.thesis_generator(flux_density_t=0.4)}}.get(circuit, {})
    p = pack_params(damper=rs.regenerative(name, policy), **kw)
    force, target, cur, re, mode = _eval(p, velocities)
    free = re > 0.0
    assert free.any() and np.array_equal(force[free], target[free])
    # 1e-12 relative (1e-9 N near Zdot = 0): two divisions and a product of doubles apart
    assert np.allclose(p[L.K_MOTOR] * cur[free], target[free], rtol=1e-12, atol=1e-9)
    # where Re is clamped at 0 the force is what the circuit gives, k i, below the target
    clamped = ~free
    assert np.array_equal(force[clamped], p[L.K_MOTOR] * cur[clamped])
    # Re clamps at 0 above the coil's k^2/Rc (the weak coil) and in the bridge's infeasible band (voltage-switched)
    if circuit == "weak coil" or (circuit == "bridge" and policy == "voltage_switched"):
        assert clamped.any() and np.all(np.abs(force[clamped]) < np.abs(target[clamped]) + 1e-9)


@pytest.mark.parametrize("name", LAWS)
@pytest.mark.parametrize("policy", ["feasible", "voltage_switched"])
def test_re_never_negative(name, policy, velocities):
    p = pack_params(damper=rs.regenerative(name, policy))
    _, _, _, re, _ = _eval(p, velocities)
    assert np.all(re >= 0.0)
    # and at low B the shunt target can exceed k^2/Rc: Re clamps at 0, never below
    weak = pack_params(damper=rs.regenerative(name, policy), generator=rs.thesis_generator(flux_density_t=0.4))
    _, _, _, re_w, _ = _eval(weak, velocities)
    assert np.all(re_w >= 0.0) and np.any(re_w == 0.0)


@pytest.mark.parametrize("name", LAWS)
def test_policies_differ_only_where_out_of_reach(name, velocities):
    pf = pack_params(damper=rs.regenerative(name, "feasible"))
    pt = pack_params(damper=rs.regenerative(name, "voltage_switched"))
    ff, tf, _, _, mf = _eval(pf, velocities)
    ft, _, _, ret, mt = _eval(pt, velocities)
    possible, reach = _reachable(pf, velocities, tf)
    out_of_reach = possible & ~reach
    assert out_of_reach.any(), "the velocity sample must cover the infeasible band"
    same = ~out_of_reach
    assert np.array_equal(ff[same], ft[same]) and np.array_equal(mf[same], mt[same])
    # out of reach: voltage-switched charges with Re = 0 and delivers less than the target; feasible meets it
    assert np.all(mt[out_of_reach] == L.MODE_CHARGING) and np.all(ret[out_of_reach] == 0.0)
    assert np.all(np.abs(ft[out_of_reach]) < np.abs(tf[out_of_reach]))
    assert np.all(mf[out_of_reach] == L.MODE_SHUNT)
    assert np.allclose(ff[out_of_reach], tf[out_of_reach], rtol=1e-12)


@pytest.mark.parametrize("name", LAWS + ("fixed_re",))
def test_power_balance_closes(name, velocities):
    d = rs.fixed_re(40.0) if name == "fixed_re" else rs.regenerative(name, "voltage_switched")
    g, c = rs.thesis_generator(), rs.thesis_circuit()
    p = pack_params(damper=d, generator=g, circuit=c)
    force, _, cur, re, mode = _eval(p, velocities)
    ein = g.motor_constant * velocities
    ps = rs.power_split(ein, cur, re, mode, c, g)
    for key in ("por_w", "pdiode_w", "prb_w", "pob_w"):
        assert np.all(ps[key] >= 0.0), key
    total = ps["por_w"] + ps["pdiode_w"] + ps["prb_w"] + ps["pob_w"]
    # round-off only: 1e-12 of the generator power (plus 1e-12 W absolute at zero velocity)
    assert np.allclose(ps["pog_w"], total, rtol=1e-12, atol=1e-12)
    assert np.allclose(ps["pog_w"], force * velocities, rtol=1e-12, atol=1e-12)  # POG = POD (ideal conversion)
    assert np.allclose(ps["pog_minus_por_w"], ps["pob_w"] + ps["pdiode_w"] + ps["prb_w"], rtol=1e-12, atol=1e-12)
    # the power stored at the rated 12 V is the same current at 12 of the 18 charging volts
    assert np.allclose(ps["pob_rated_w"], ps["pob_w"] * c.rated_voltage_v / c.battery_voltage_v, rtol=1e-12, atol=0)


@pytest.mark.parametrize("name", LAWS)
def test_controller_is_sign_symmetric_in_mode_choice(name, velocities):
    # erratum E7: both strokes can charge through the bridge
    p = pack_params(damper=rs.regenerative(name))
    _, _, _, _, mode = _eval(p, velocities)
    assert np.any(mode[velocities < 0] == L.MODE_CHARGING) and np.any(mode[velocities > 0] == L.MODE_CHARGING)


def test_controller_is_sign_symmetric():
    p = pack_params(damper=rs.regenerative("continuous_symmetric"))
    z = np.linspace(0.01, 2.0, 200)
    fp, _, ip, rp, mp = _eval(p, z)
    fn, _, i_n, rn, mn = _eval(p, -z)
    assert np.allclose(fn, -fp, rtol=1e-14) and np.allclose(i_n, -ip, rtol=1e-14)
    assert np.allclose(rn, rp, rtol=1e-14) and np.array_equal(mn, mp)


def test_motor_constant_and_shunt_damping():
    # erratum E5: F = k i with k = B L Lm/Lc; below the threshold the fixed-Re damper is c = k^2/(Rc + Re)
    g = rs.thesis_generator()
    re = 50.0
    p = pack_params(damper=rs.fixed_re(re), generator=g)
    z = np.linspace(-0.04, 0.04, 81)  # |E_in| < E_ch = 19.4 V
    force, _, cur, _, mode = _eval(p, z)
    assert np.all(mode == L.MODE_SHUNT)
    assert np.allclose(force, g.motor_constant**2 / (g.coil_resistance_ohm + re) * z, rtol=1e-13, atol=1e-13)
    assert np.allclose(force, g.motor_constant * cur, rtol=1e-14)


def test_fixed_re_charging_branch():
    g, c = rs.thesis_generator(), rs.thesis_circuit()
    re = 20.0
    p = pack_params(damper=rs.fixed_re(re), generator=g, circuit=c)
    z = np.array([0.1, 0.5, -0.3])
    force, _, cur, _, mode = _eval(p, z)
    k = g.motor_constant
    expect_i = np.sign(z) * (np.abs(k * z) - c.threshold_v) / (g.coil_resistance_ohm + re + c.battery_resistance_ohm)
    assert np.all(mode == L.MODE_CHARGING)
    assert np.allclose(cur, expect_i, rtol=1e-14)


def test_compiled_twins_equal_plain_python(velocities):
    for d in (rs.conventional(), rs.fixed_re(30.0), *(rs.regenerative(n, pol) for n in LAWS for pol in ("feasible", "voltage_switched", "as_printed"))):
        p = pack_params(damper=d)
        for z in velocities[::37]:
            py = damper_force(float(z), 0.0, p)
            jit = _twins.JIT["damper_force"](float(z), 0.0, p)
            for a, b in zip(py, jit):
                assert (a == b) or (math.isnan(a) and math.isnan(b)) or abs(a - b) <= 1e-12 * max(1.0, abs(a))


def test_required_re_reproduces_the_law_in_each_mode():
    g, c = rs.thesis_generator(), rs.thesis_circuit()
    law = rs.ContinuousAsymmetricLaw()
    z = np.concatenate([np.linspace(-1.5, -0.01, 150), np.linspace(0.01, 1.5, 150)])
    re_sh, re_ch = rs.required_re(z, law, g, c)
    k, rc, rb = g.motor_constant, g.coil_resistance_ohm, c.battery_resistance_ohm
    # shunt: F = k^2 Z / (Rc + Re); charging: |F| = k (|E_in| - E_ch) / (Rc + Re + r_b)
    assert np.allclose(k * k * z / (rc + re_sh), law.force(z), rtol=1e-12)
    ok = ~np.isnan(re_ch)
    assert ok.any() and not ok[np.abs(z) * k <= c.threshold_v].any()
    assert np.allclose(k * (np.abs(k * z[ok]) - c.threshold_v) / (rc + re_ch[ok] + rb), np.abs(law.force(z[ok])), rtol=1e-12)


def test_printed_re_law_is_the_secant_of_the_printed_damper_law():
    """Erratum E4: the printed (2.4.21) is right for the printed (2.2.1), jump included; only E3 changes it.

    Printed (2.2.1), rebound above the knee: C3 a2 + C4 [Zdot - a2 sign(Zdot)]. Printed (2.4.21):
    Re = k^2 / (C4 + [C3 - C4 sign(Zdot)] a2/Zdot) - Rc, whose denominator must be that force over
    Zdot. With the continuous (2.2.1) of E3 the same secant gives C4 + (C3 - C4) a2/Zdot, which is
    what the controller implements.
    """
    law = rs.PiecewiseLinearLaw()
    c3, c4, a2 = law.c3_ns_per_m, law.c4_ns_per_m, law.a2_mps
    z = np.linspace(-1.0, a2 - 1e-3, 400)  # rebound beyond the knee, where both lines apply
    printed_force = c3 * a2 + c4 * (z - a2 * np.sign(z))
    printed_secant = c4 + (c3 - c4 * np.sign(z)) * a2 / z
    # relative 1e-12: the same algebra in two orders, round-off only
    assert np.allclose(printed_force / z, printed_secant, rtol=1e-12)
    g = rs.thesis_generator()
    k2, rc = g.motor_constant**2, g.coil_resistance_ohm
    re_printed = k2 / printed_secant - rc
    re_implemented, _ = rs.required_re(z, law, g, rs.thesis_circuit())
    assert np.allclose(re_implemented, k2 / (c4 + (c3 - c4) * a2 / z) - rc, rtol=1e-12)
    # and the two laws differ exactly by the jump of E3: the printed force is off by 2 C4 a2 = -199.9 N
    assert np.allclose(printed_force - law.force(z), 2 * c4 * a2, rtol=1e-12)
    assert np.all(np.abs(re_printed - re_implemented) > 1.0)  # ohm: a real difference, not round-off


def test_thesis_policy_name_is_a_deprecated_alias():
    with pytest.warns(DeprecationWarning, match="'thesis' is deprecated.*'voltage_switched'"):
        old = rs.regenerative("discontinuous_asymmetric", "thesis")
    assert old == rs.regenerative("discontinuous_asymmetric", "voltage_switched")
    with pytest.raises(rs.ParameterError, match="policy = 'printed': must be one of"):
        rs.regenerative("discontinuous_asymmetric", "printed")


@pytest.mark.parametrize("name", LAWS)
def test_as_printed_policy_follows_the_printed_equations(name, velocities):
    """(2.4.22)/(2.4.23) literally: Re = [k (k - E_ch) - (Rc + r_b)]/secant, F = k (k - E_ch) Zdot/(Rc + Re + r_b)."""
    g, c = rs.thesis_generator(), rs.thesis_circuit()
    p = pack_params(damper=rs.regenerative(name, "as_printed"), generator=g, circuit=c)
    force, target, cur, re, mode = _eval(p, velocities)
    k, rc, rb, ech = g.motor_constant, g.coil_resistance_ohm, c.battery_resistance_ohm, c.threshold_v
    above = np.abs(k * velocities) > ech
    assert np.array_equal(mode == L.MODE_CHARGING, above)  # charges wherever |E_in| > E_ch: no infeasible band
    sec = target[above] / velocities[above]
    # round-off only (1e-12): these are the printed formulas evaluated in SI units
    assert np.allclose(re[above], (k * (k - ech) - (rc + rb)) / sec, rtol=1e-12)
    assert np.all(re >= 0.0)
    assert np.allclose(force[above], k * (k - ech) * velocities[above] / (rc + re[above] + rb), rtol=1e-12)
    # so the force misses the target by the factor 1 / (1 + (Rc + r_b)(secant - 1)/(k (k - E_ch))), secant in N s/m
    ratio = 1.0 / (1.0 + (rc + rb) * (sec - 1.0) / (k * (k - ech)))
    assert np.allclose(force[above] / target[above], ratio, rtol=1e-12)
    assert 0.7 < ratio.min() < ratio.max() < 1.0  # a few to tens of % below the target, never above
    shunt = ~above  # in shunt it is the exact (2.4.21)
    assert np.allclose(force[shunt], target[shunt], rtol=1e-12, atol=1e-9)


@pytest.mark.parametrize("name", LAWS)
def test_as_printed_power_balance_does_not_close(name, velocities):
    """The printed (2.4.22) puts E_ch Zdot, not E_ch, across the bridge: E_ch |i| (|Zdot| - 1) is unaccounted for."""
    g, c = rs.thesis_generator(), rs.thesis_circuit()
    p = pack_params(damper=rs.regenerative(name, "as_printed"), generator=g, circuit=c)
    _, _, cur, re, mode = _eval(p, velocities)
    ps = rs.power_split(g.motor_constant * velocities, cur, re, mode, c, g)
    missing = ps["pog_w"] - (ps["por_w"] + ps["pdiode_w"] + ps["prb_w"] + ps["pob_w"])
    from regen_suspension.circuit import as_printed_imbalance_w

    expected = as_printed_imbalance_w(velocities, cur, mode, c)
    assert np.allclose(missing, expected, rtol=1e-9, atol=1e-9)  # round-off of W-sized terms
    ch = mode == L.MODE_CHARGING
    assert np.abs(expected[ch]).max() > 1.0  # not a round-off effect: watts at the velocities sampled


@pytest.mark.parametrize("re", [0.0, 20.0, 194.0, 600.0])
def test_fixed_re_current_and_force_within_ulps_of_the_quotient(re, velocities):
    # fixed_damper_force multiplies E_in by the loop's conductance 1/(Rc + Re [+ r_b]) that pack_params stores
    # once: the reciprocal's rounding and the product's (each within half an ulp) against the quotient's own
    # half ulp put the two within 2 ulp of each other, never further (a wrong conductance is off by far more)
    from regen_suspension.circuit import fixed_damper_force, quasi_static_current

    # The force is C Zdot (- F0 sign Zdot), C and F0 from pack_params, not k i: the two forms round at most 6 and
    # 4 times at the scale M = C |Zdot| (>= |F| and F0), each by half an ulp of it, so they differ by at most
    # 5 ulp of M
    p = pack_params(damper=rs.fixed_re(re))
    modes = set()
    for z in velocities:
        f, _, i, r, mode, di = fixed_damper_force(float(z), p)
        quotient = quasi_static_current(float(z), mode, p[L.RE_FIXED], p)
        assert abs(i - quotient) <= 2.0 * np.spacing(abs(quotient)), (z, mode, i, quotient)
        c = p[L.C_CHARGING] if mode == L.MODE_CHARGING else p[L.C_SHUNT]
        assert abs(f - p[L.K_MOTOR] * i) <= 5.0 * np.spacing(c * abs(z)), (z, mode, f, p[L.K_MOTOR] * i)
        assert r == re and di == 0.0
        modes.add(mode)
    assert modes == {L.MODE_SHUNT, L.MODE_CHARGING}  # both of its branches were checked


def test_wheel_terms_fast_paths_equal_damper_force(velocities):
    # wheel_terms calls fixed_damper_force (fixed Re, no coil state) and target_force (a passive law) itself,
    # not through damper_force: the same numbers to the bit for every damper, plain and compiled
    from regen_suspension.model import wheel_terms

    dampers = (rs.conventional(), rs.fixed_re(30.0), rs.fixed_re(0.0),
               *(rs.regenerative(n, pol) for n in LAWS for pol in ("feasible", "voltage_switched")))
    for d in dampers:
        for gen in (rs.thesis_generator(), rs.thesis_generator(inductance=True)):
            p = pack_params(damper=d, generator=gen)
            for z in velocities[::53]:
                for fn, wt in ((damper_force, wheel_terms), (_twins.JIT["damper_force"], _twins.JIT["wheel_terms"])):
                    want = fn(float(z), 0.3, p, 0)  # (force, target, current, re, mode, di); current 0.3 A
                    terms = wt(0.0, float(z), 0.0, 0.0, 0.3, 0.0, 0.0, p, 0)  # the body point at Zdot = z
                    got = (*terms[3:8], terms[2])
                    for a, b in zip(want, got):
                        assert a == b or (math.isnan(a) and math.isnan(b)), (d, z, want, got)
