"""The road metrics' compiled pass against the same estimators on the channel arrays.

:func:`regen_suspension.metrics.road_metrics` reduces the kernel's records in one compiled pass
(:mod:`regen_suspension.road_pass`); :func:`~regen_suspension.metrics.road_metrics_from_columns`
is the reference, the estimators written on the channel arrays. They must agree on every damper,
switching policy, circuit (with and without its clamp, charging or not) and model.
"""
import numpy as np
import pytest

import regen_suspension as rs
from regen_suspension import metrics as M
from regen_suspension import simulation as S
from regen_suspension import step_rule
from regen_suspension.parameters import CircuitParams, thesis_generator

# The two differ only in the order of their sums: the pass sums the trapezoid with weights over the
# samples and corrects the intervals that switch, the reference sums interval by interval, and
# NumPy's reductions are pairwise. Over 1e4-1e5 samples that moves a sum by a few 1e-14 of itself
# (7e-14 was the largest of 115 cases); 1e-10 leaves room and still fails on any estimator slip,
# which moves a metric by 1e-6 or more (one interval of 1e4).
RTOL = 1e-10


def _study_cases():
    # the step-rule study's cases at two of its speeds: every damper, policy, circuit and model, both roads
    out = [(lab, kw) for lab, kw in step_rule.cases(length_m=200.0) if "30 km/h" in lab or "80 km/h" in lab]
    road = rs.city_road(length_m=200.0)
    out += [
        ("clamp 20 V, inductance", dict(road=road, damper=rs.regenerative(), speed_kmh=50,
                                        generator=thesis_generator(inductance=True),
                                        circuit=CircuitParams(clamp_voltage_v=20.0))),
        ("converter clamp 20 V, inductance", dict(road=road, damper=rs.regenerative(), speed_kmh=50,
                                                  generator=thesis_generator(inductance=True),
                                                  circuit=rs.converter_circuit(clamp_voltage_v=20.0))),
        ("not charging", dict(road=road, damper=rs.regenerative(), speed_kmh=50, circuit=CircuitParams(charging=False))),
        ("linear passive", dict(road=road, damper=rs.linear(1500.0), speed_kmh=50)),
    ]
    return out


CASES = _study_cases()


def _compare(a, b, label):
    assert list(a.index) == list(b.index), label
    av, bv = a.to_numpy(float), b.to_numpy(float)
    assert (np.isnan(av) == np.isnan(bv)).all(), (label, a.index[np.isnan(av) != np.isnan(bv)].tolist())
    ok = ~np.isnan(bv)
    bad = np.abs(av[ok] - bv[ok]) > RTOL * np.abs(bv[ok])
    assert not bad.any(), (label, [(k, x, y) for k, x, y in zip(a.index[ok][bad], av[ok][bad], bv[ok][bad])])


@pytest.mark.parametrize("label", [lab for lab, _ in CASES])
def test_the_compiled_pass_equals_the_estimators_on_the_channels(label):
    kw = dict(CASES)[label]
    run = S.simulate(**kw)
    corners = [run.corner(w) for w in run.wheels]
    for c in corners:
        for energy in (True, False):
            _compare(M.road_metrics(c, energy=energy), M.road_metrics_from_columns(c, energy=energy),
                     f"{label} {c.params['case']} energy={energy}")
    if len(corners) > 1:  # the vehicle's own metrics read its corners through the same pass
        m = run.metrics()
        w = run.wheels[-1]
        assert m[f"dlc_{w}"] == pytest.approx(M.road_metrics_from_columns(run.corner(w))["dlc"], rel=RTOL)
        assert m[f"dlc_{w}"] == M.road_metrics(run.corner(w))["dlc"]  # the same pass, the same number


def test_the_cases_cover_what_the_pass_distinguishes():
    """Every branch of the pass is exercised: jumps located, crossings, both circuits, clamp, no charging."""
    runs = {lab: S.simulate(**kw) for lab, kw in CASES if "80 km/h" in lab or "clamp" in lab or "not" in lab}
    assert any(M._force_jumps(r) for r in runs.values() if r.wheels == ("",))
    assert any(r.circuit.name == "converter" for r in runs.values() if r.wheels == ("",))
    clamped = [r for lab, r in runs.items() if "clamp" in lab]
    assert all(M.road_metrics(r)["mean_pclamp_w"] > 0.0 for r in clamped)  # the clamp conducts in both
    assert M.road_metrics(runs["not charging"])["charging_fraction"] == 0.0


def test_a_run_without_records_falls_back_to_the_channels():
    run = rs.simulate(rs.city_road(length_m=200.0), rs.regenerative(), 40)
    m = M.road_metrics(run)
    run.cols  # built from the records first
    run.quarter_records = None  # then dropped: what a run built from channels alone has
    assert M.road_metrics(run).equals(M.road_metrics_from_columns(run))
    _compare(M.road_metrics(run), m, "fallback")


def test_a_too_short_window_is_refused_by_both():
    run = rs.simulate(rs.city_road(length_m=200.0), rs.regenerative(), 40)
    for fn in (M.road_metrics, M.road_metrics_from_columns):
        with pytest.raises(ValueError, match="too short for settle_s = 30"):
            fn(run, settle_s=30.0)
