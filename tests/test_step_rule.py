"""The step rule is the one its stored convergence study chose, and the study's file is what the code computes."""
import pytest

from regen_suspension import simulation as S
from regen_suspension import step_rule as SR


@pytest.fixture(scope="module")
def stored():
    return SR.stored()


def _rows(df, cap, spp):
    return df[(df["dt_max_s"] == cap) & (df["steps_per_period"] == spp)]


def test_the_rule_in_use_meets_the_bar_on_every_case_of_the_study(stored):
    used = _rows(stored, S.DT_MAX_S, S.STEPS_PER_PERIOD)
    labels = [label for label, _ in SR.cases()]
    # the file covers today's cases under the rule in use: a changed case list or rule means a stale file
    assert list(used["case"]) == labels
    assert used["meets_bar"].all(), used.loc[~used["meets_bar"], ["case", "worst_metric", "max_rel_change"]]
    assert (used["max_rel_change"] <= SR.TOLERANCE).all() and (used["tracking_change"] <= SR.TOLERANCE).all()
    # a real comparison on every case: each one compares at least six non-zero metrics
    assert (used["metrics"] >= 6).all()


def test_every_looser_rule_studied_misses_the_bar_on_the_symmetric_law_s_sampled_metrics(stored):
    looser = [r for r in SR.RULES if r != (S.DT_MAX_S, S.STEPS_PER_PERIOD)]
    assert looser, "the study tries at least one rule besides the one in use"
    for cap, spp in looser:
        rows = _rows(stored, cap, spp)
        assert len(rows) == len(SR.cases())
        # a looser rule that met the bar everywhere should be the rule in use: the study would be stale
        failing = rows[~rows["meets_bar"]]
        assert len(failing) >= 1, (cap, spp)
        # what the module's docstring says of them: the misses are on the symmetric law, the cap alone misses on
        # the voltage-switched policy's tracking error only, and every miss is on a metric sampled from the records
        # whose sampling alone moves it by more than the bar (the next test)
        assert failing["case"].str.contains("continuous_symmetric").all()
        if spp == S.STEPS_PER_PERIOD:
            assert (failing["max_rel_change"] <= SR.TOLERANCE).all() and (failing["tracking_change"] > SR.TOLERANCE).all()
            assert failing["case"].str.contains("voltage_switched").all()
        over = failing[failing["max_rel_change"] > SR.TOLERANCE]
        assert set(over["worst_metric"]) <= {"charging_fraction", "liftoff_fraction"}, set(over["worst_metric"])
        # and a looser rule takes fewer steps: the reason to want it
        assert rows["steps"].sum() < _rows(stored, S.DT_MAX_S, S.STEPS_PER_PERIOD)["steps"].sum()


@pytest.mark.parametrize("rule_index", [0, 2])
def test_a_stored_row_is_what_the_code_computes(stored, rule_index):
    cap, spp = SR.RULES[rule_index]
    label = "quarter, city (two-slope stand-in), 50 km/h, continuous_symmetric voltage_switched"
    row = _rows(stored, cap, spp).set_index("case").loc[label]
    got = SR.compare(dict(SR.cases())[label], cap, spp)
    assert got["dt_s"] == row["dt_s"] and got["steps"] == row["steps"] and got["worst_metric"] == row["worst_metric"]
    # each change is a difference of two runs' metrics (~1e-4 apart): round-off in either moves it by ~1e-11
    # relative; 1e-6 also allows another libm
    assert got["max_rel_change"] == pytest.approx(row["max_rel_change"], rel=1e-6)
    assert got["tracking_change"] == pytest.approx(row["tracking_change"], rel=1e-6)
    assert got["meets_bar"] == row["meets_bar"]


def test_a_rule_tried_is_undone_even_when_the_run_fails():
    before = S.STEPS_PER_PERIOD
    with pytest.raises(RuntimeError):
        with SR.with_steps_per_period(3):
            assert S.STEPS_PER_PERIOD == 3
            raise RuntimeError("a case failed")
    assert S.STEPS_PER_PERIOD == before


def test_the_misses_of_the_looser_rules_are_the_metrics_sampling_not_the_integration():
    sp = SR.stored_sampling()
    spread = SR.sampling_spread(sp)
    vs = "quarter, city (two-slope stand-in), 30 km/h, continuous_symmetric voltage_switched"
    # one converged integration (0.15 ms), only the sample interval changed: the tracking error of the law the
    # looser rules miss on moves by more than the bar, and by more than a step halving under the rule in use does
    assert spread.loc[vs, "tracking_rel"] > SR.TOLERANCE
    used = _rows(SR.stored(), S.DT_MAX_S, S.STEPS_PER_PERIOD).set_index("case")
    assert spread.loc[vs, "tracking_rel"] * sp.loc[sp["case"] == vs, "tracking_rel"].mean() > 10 * used.loc[vs, "tracking_change"]
    # the lift-off fraction the (2 ms, 6) rule missed on moves by more than the bar from sampling alone
    off = "quarter, off-road (two-slope stand-in x1.5), 50 km/h, continuous_symmetric feasible"
    assert spread.loc[off, "liftoff_fraction"] > SR.TOLERANCE
    # the integration is converged there: the ride metrics move by far less (a sampled RMS, a trapezoid mean)
    assert (spread[["rms_acc_mps2", "dlc"]] < 2e-4).all().all()
    # the file is what the code computes: one case's two intervals at the fixed step, again
    again = SR.sampling([vs], intervals=(1e-3, 6e-4))
    kept = sp[(sp["case"] == vs) & sp["record_dt_s"].isin([1e-3, 6e-4])].reset_index(drop=True)
    for k in SR.SAMPLED_METRICS:
        # the same runs through the same code; 1e-9 allows another libm
        assert again[k].to_numpy() == pytest.approx(kept[k].to_numpy(), rel=1e-9, abs=1e-15), k
