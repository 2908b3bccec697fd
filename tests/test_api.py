"""Public API: one call per default, results carry their parameters, documented columns."""
import numpy as np
import pytest

import regen_suspension as rs


def test_public_api_is_explicit():
    import inspect

    listed = rs.__all__
    assert len(listed) == len(set(listed)), "a name listed twice"
    assert all(hasattr(rs, n) for n in listed)
    # every function and class the package's top level offers is listed: nothing public by accident
    public = {n for n, v in vars(rs).items() if not n.startswith("_") and (inspect.isfunction(v) or inspect.isclass(v))}
    assert public <= set(listed), sorted(public - set(listed))
    # and every listed callable says what it does
    assert [n for n in listed if callable(getattr(rs, n)) and not inspect.getdoc(getattr(rs, n))] == []


def test_run_is_time_indexed_and_documented(city):
    run = rs.simulate(city, rs.regenerative(), 50.0, 5.0)
    df = run.df
    assert df.index.name == "t_s" and df.index.is_monotonic_increasing
    assert set(df.columns) <= set(rs.CHANNEL_DOCS)
    assert run.params["speed_kmh"] == 50.0 and run.params["damper"] == "continuous_asymmetric"
    assert run.params["policy"] == "feasible" and run.params["stand_in"] is True
    assert run.params["dt_s"] == pytest.approx(run.case.dt_s)


def test_sweeps_return_one_row_per_case_indexed_by_the_swept_parameter(city):
    sw = rs.sine_sweep([1.0, 2.0, 3.0], 0.01, "conventional")
    assert list(sw.index) == [1.0, 2.0, 3.0] and sw.index.name == "freq_hz"
    assert (sw["error"] == "").all() and (sw["damper"] == "conventional").all()
    sp = rs.speed_sweep([20.0, 40.0], city.with_(length_m=200.0), ["conventional", "continuous_symmetric"])
    assert sp.index.names == ["road_name", "damper_name", "speed_kmh"]
    assert len(sp) == 4
    assert list(sp.index.get_level_values("damper_name")) == ["conventional"] * 2 + ["continuous_symmetric"] * 2


def test_make_rhs_works_with_solve_ivp():
    from scipy.integrate import solve_ivp

    p = rs.pack_params(damper=rs.conventional())
    xo, vo = rs.SineRoad(0.01, 1.0).functions()
    sol = solve_ivp(rs.make_rhs(p, xo, vo), (0.0, 1.0), np.zeros(5), max_step=1e-2)
    assert sol.success and np.abs(sol.y[0]).max() > 1e-4
