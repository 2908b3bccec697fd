"""Library grid sweeps: grids, failures, checkpoints, and the same numbers on every executor."""
import multiprocessing
from concurrent.futures import ProcessPoolExecutor

import numpy as np
import pandas as pd
import pytest

import regen_suspension as rs
from regen_suspension import design, paths, sweeps
from regen_suspension.parameters import ParameterError

SMALL = {"speed_kmh": [40.0, 60.0], "damper": "fixed_re", "re_ohm": [0.0, 50.0, 300.0], "length_m": 300.0}
VEHICLES = {"speed_kmh": 40.0, "model": ["half", "full"], "preset": ["thesis_car", "city_bus"],
            "damper": "continuous_symmetric", "length_m": 300.0}
MIXED = [SMALL, {"speed_kmh": 50.0, "damper": ["conventional", "continuous_symmetric"], "road": ["city", "offroad"],
                 "length_m": 300.0, "flux_density_t": [1.0, 1.37]}, VEHICLES]


def test_grid_points_product_and_union():
    pts = sweeps.grid_points(MIXED)
    assert len(pts) == 2 * 3 + 2 * 2 * 2 + 2 * 2
    assert pts[0]["speed_kmh"] == 40.0 and pts[0]["re_ohm"] == 0.0 and pts[0]["road"] == "city"
    assert pts[13] == sweeps.check_point({"speed_kmh": 50.0, "damper": "continuous_symmetric", "road": "offroad",
                                          "length_m": 300.0, "flux_density_t": 1.37})
    assert "model" not in pts[13]  # a quarter-car point stays what it was before vehicles existed
    assert pts[-1]["model"] == "full" and pts[-1]["preset"] == "city_bus" and pts[-1]["sizing"] == "units"


@pytest.mark.parametrize("grid, words", [
    ({"speed_kph": [40.0]}, ["speed_kph", "speed_kmh", "flux_density_t"]),
    ({"damper": "fixed_re", "re_ohm": [1.0]}, ["speed_kmh missing"]),
    ({"speed_kmh": 40.0, "road": "gravel"}, ["road = 'gravel'", "city", "offroad"]),
    ({"speed_kmh": []}, ["speed_kmh", "at least one"]),
])
def test_bad_grid_names_what_is_wrong(grid, words):
    with pytest.raises(ParameterError) as exc:
        sweeps.grid_points(grid)
    for w in words:
        assert w in str(exc.value)


def test_grid_sweep_equals_speed_sweep():
    df = sweeps.grid_sweep(SMALL, progress=False)
    ref = rs.speed_sweep([40.0, 60.0], rs.city_road(length_m=300.0), [rs.fixed_re(r) for r in (0.0, 50.0, 300.0)])
    for _, row in df.iterrows():
        r = sweeps.curve(ref, rs.city_road(length_m=300.0).name, f"fixed_re {row['re_ohm']:g} ohm").loc[row["speed_kmh"]]
        for k in ("rms_acc_mps2", "dlc", "mean_pob_w", "efficiency_mean"):
            assert row[k] == r[k], k  # the same case through the same code: identical to the last bit


def test_a_bad_point_keeps_its_row_and_the_others_run():
    df = sweeps.grid_sweep({"speed_kmh": 40.0, "damper": "fixed_re", "re_ohm": [50.0, -5.0], "length_m": 300.0},
                           progress=False)
    assert df.loc[0, "error"] == "" and df.loc[0, "rms_acc_mps2"] > 0
    assert "re_ohm" in df.loc[1, "error"] and "-5" in df.loc[1, "error"] and np.isnan(df.loc[1, "rms_acc_mps2"])


def test_a_speed_sweep_of_a_half_or_full_car_is_refused_by_name():
    # its run has no quarter car's channels: it had failed every case with "metrics failed: 'as_mps2'"
    for kind in ("half", "full"):
        with pytest.raises(ParameterError, match=f"vehicle = a {kind} car: speed_sweep runs the quarter car.*grid_sweep"):
            rs.speed_sweep([40.0], rs.city_road(length_m=300.0), "continuous_asymmetric",
                           vehicle=rs.vehicle_preset("thesis_car", kind))


def test_checkpoint_skips_finished_chunks(tmp_path, monkeypatch):
    first = sweeps.grid_sweep(SMALL, checkpoint=tmp_path, chunk_size=2, progress=False)
    files = sorted(tmp_path.glob("chunk-*.pkl"))
    assert len(files) == 3
    files[1].unlink()  # as if the sweep had been interrupted before that chunk finished
    calls = []
    real = sweeps.run_points
    monkeypatch.setattr(sweeps, "run_points", lambda pts, **kw: calls.append(len(pts)) or real(pts, **kw))
    again = sweeps.grid_sweep(SMALL, checkpoint=tmp_path, chunk_size=2, progress=False)
    assert calls == [2], "only the missing chunk ran"
    pd.testing.assert_frame_equal(first, again, check_exact=True)
    assert not list(tmp_path.glob("*.tmp")), "no temporary file left behind"


def test_a_forked_process_pool_is_refused():
    with ProcessPoolExecutor(1, mp_context=multiprocessing.get_context("fork")) as pool:
        with pytest.raises(ParameterError, match="spawn"):
            sweeps.grid_sweep(SMALL, executor=pool, progress=False)


def test_process_pool_gives_identical_results():
    serial = sweeps.grid_sweep(MIXED, progress=False)
    with ProcessPoolExecutor(2, mp_context=multiprocessing.get_context("spawn")) as pool:
        pooled = sweeps.grid_sweep(MIXED, executor=pool, chunk_size=3, progress=False)
    pd.testing.assert_frame_equal(serial, pooled, check_exact=True)


def test_dask_local_cluster_gives_identical_results():
    distributed = pytest.importorskip("distributed")
    from regen_suspension import jit_cache
    from regen_suspension.workflow.dask_workers import dask_executor, worker_state

    serial = sweeps.grid_sweep(MIXED, progress=False)  # compiles (or loads) every shape here first
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None) as cl, \
            distributed.Client(cl) as client:
        ex = dask_executor(client)
        dask = sweeps.grid_sweep(MIXED, executor=ex, chunk_size=2, progress=False)  # 9 chunks on 2 workers
        states = list(client.run(worker_state).values())
    pd.testing.assert_frame_equal(serial, dask, check_exact=True)
    # every worker keys its compiled cache to the source it imported, which is this process's
    assert {s["code_key"] for s in states} == {jit_cache.CODE_KEY}
    assert {s["cache_path"] for s in states} == {str(jit_cache.compiled_dir())}
    # each model shape's integrator compiled once per worker (quarter, half and full car), not per task; every
    # point is a road case, reduced while it integrates: each shape's one-case loop (streamed), not the generic kernel
    assert all(s["signatures"] and set(s["signatures"].values()) == {1} for s in states), states
    assert set().union(*(s["signatures"] for s in states)) == {"run_1_1", "run_2_2", "run_3_4"}
    assert all(s["threading_layer"] == "omp" for s in states)
    # the serial sweep above filled the shared folder: the workers loaded the integrators, compiled none
    assert all(s["cache_hits"] > 0 and s["cache_misses"] == 0 for s in states), states


def test_cached_speed_sweep_is_the_sweep_and_its_key_holds_every_input(tmp_path, monkeypatch):
    monkeypatch.setenv("REGEN_CACHE_DIR", str(tmp_path))
    city = rs.city_road(length_m=200.0)
    args = ([30.0, 60.0], [city], ["conventional", "continuous_symmetric"])
    fresh = rs.speed_sweep(*args)
    first = rs.speed_sweep(*args, cache=True)
    files = sorted(tmp_path.glob("speed-sweep-*.pkl"))
    assert len(files) == 1
    again = rs.speed_sweep(*args, cache=True)  # read back from the file
    pd.testing.assert_frame_equal(fresh, first, check_exact=True)
    pd.testing.assert_frame_equal(fresh, again, check_exact=True)
    # any other input is another entry: the road, a damper's law, the generator, the speeds
    rougher = rs.speed_sweep([30.0, 60.0], [city.scaled(2.0)], args[2], cache=True)
    other_b = rs.speed_sweep(*args, generator=rs.thesis_generator(flux_density_t=1.1), cache=True)
    speeds = rs.speed_sweep([30.0, 50.0], *args[1:], cache=True)
    assert len(list(tmp_path.glob("speed-sweep-*.pkl"))) == 4
    assert not rougher["rms_acc_mps2"].equals(fresh["rms_acc_mps2"])
    assert not other_b["mean_pob_w"].equals(fresh["mean_pob_w"])
    assert list(speeds.index.get_level_values("speed_kmh").unique()) == [30.0, 50.0]


def test_cached_sine_sweep_is_the_sweep_and_long_arrays_key_in_full(tmp_path, monkeypatch):
    monkeypatch.setenv("REGEN_CACHE_DIR", str(tmp_path))
    f = [1.0, 9.0]
    fresh = rs.sine_sweep(f, 0.01, rs.conventional())
    first = rs.sine_sweep(f, 0.01, rs.conventional(), cache=True)
    again = rs.sine_sweep(f, 0.01, rs.conventional(), cache=True)
    assert len(list(tmp_path.glob("sine-sweep-*.pkl"))) == 1
    pd.testing.assert_frame_equal(fresh, first, check_exact=True)
    pd.testing.assert_frame_equal(fresh, again, check_exact=True)
    other = rs.sine_sweep(f, 0.01, rs.regenerative("continuous_symmetric"), cache=True)
    assert len(list(tmp_path.glob("sine-sweep-*.pkl"))) == 2
    assert not other["acc_trans"].equals(fresh["acc_trans"])
    # numpy's repr elides arrays over 1000 entries and rounds to 8 digits; the key must not
    a = np.linspace(0.0, 1.0, 5000)
    b = a.copy()
    b[2500] += 1e-12
    assert sweeps.input_key((a,)) != sweeps.input_key((b,))
    assert sweeps.input_key((a,)) == sweeps.input_key((a.copy(),))
    # a measured profile is keyed by its values, not by its label alone (its arrays are left out of the dataclass repr)
    from regen_suspension.roads import MeasuredRoad

    x = np.linspace(0.0, 100.0, 2001)
    one = MeasuredRoad(x, 1e-3 * np.sin(x), label="street")
    edited = MeasuredRoad(x, 1e-3 * np.sin(x) + np.where(x == 50.0, 1e-9, 0.0), label="street")
    assert sweeps.input_key((one,)) != sweeps.input_key((edited,))
    assert sweeps.input_key((one,)) == sweeps.input_key((MeasuredRoad(x.copy(), 1e-3 * np.sin(x), label="street"),))


def test_a_second_process_waits_for_a_cached_result_instead_of_computing_it(tmp_path, monkeypatch):
    import subprocess
    import sys
    import time

    monkeypatch.setenv("REGEN_CACHE_DIR", str(tmp_path / "cache"))
    signal = tmp_path / "locked"
    child = (
        "import pickle, sys, time\n"
        "from pathlib import Path\n"
        "import pandas as pd\n"
        "from regen_suspension import paths, sweeps\n"
        "path = paths.cache_dir() / f\"probe-{sweeps.input_key(('probe', 1))}.pkl\"\n"
        "with paths.computing(path):\n"
        "    Path(sys.argv[1]).write_text('locked')\n"
        "    time.sleep(1.0)\n"
        "    paths.write_atomic(path, pickle.dumps(pd.DataFrame({'x': [42.0], 'error': ['']})))\n")
    proc = subprocess.Popen([sys.executable, "-c", child, str(signal)])
    try:
        for _ in range(600):  # the child holds the lock before this process asks
            if signal.exists() or proc.poll() is not None:
                break
            time.sleep(0.05)
        assert signal.exists(), "the child never took the lock"

        def compute():
            raise AssertionError("computed although another process was computing the same result")

        df = sweeps._through_cache("probe", ("probe", 1), compute)
    finally:
        assert proc.wait(timeout=60) == 0
    assert df["x"].tolist() == [42.0]


def test_busy_says_whether_another_holder_computes_the_result(tmp_path):
    """paths.busy: True only while a computing lock is held (flock: a second open file is another holder,
    in this process too), never when the result is there."""
    path = tmp_path / "probe.pkl"
    assert not paths.busy(path)  # no lock file yet
    with paths.computing(path):
        assert paths.busy(path)
    assert not paths.busy(path)  # released
    with paths.computing(path):
        path.write_bytes(b"done")
        assert not paths.busy(path)  # the file is there: nothing to wait for


def test_the_results_cache_keeps_the_recently_used_within_its_cap(tmp_path, monkeypatch):
    """Every edit of the package keys new results: past REGEN_CACHE_MB the least recently used go, where a
    load counts as a use; the result just written stays."""
    import os

    monkeypatch.setenv("REGEN_CACHE_MB", "2.5")
    blob = np.zeros(125_000)  # 1 MB pickled

    def put(name):
        return paths.cached_pickle(tmp_path / f"{name}.pkl", lambda: blob.copy())

    def never():
        raise AssertionError("computed although the file is kept")

    put("a")
    put("b")
    assert {f.name for f in tmp_path.glob("*.pkl")} == {"a.pkl", "b.pkl"}  # 2 MB: within the cap
    os.utime(tmp_path / "a.pkl", (1000.0, 1000.0))  # a was written and used first
    os.utime(tmp_path / "b.pkl", (2000.0, 2000.0))
    assert paths.cached_pickle(tmp_path / "a.pkl", never).size == blob.size  # ... and then used again
    assert (tmp_path / "a.pkl").stat().st_mtime == 1000.0  # a use is not a write
    put("c")  # 3 MB: the least recently used, b, goes
    assert {f.name for f in tmp_path.glob("*.pkl")} == {"a.pkl", "c.pkl"}
    monkeypatch.setenv("REGEN_CACHE_MB", "0.5")  # below one result: all but the one just written
    put("d")
    assert {f.name for f in tmp_path.glob("*.pkl")} == {"d.pkl"}
    monkeypatch.setenv("REGEN_CACHE_MB", "lots")
    with pytest.raises(ValueError, match="REGEN_CACHE_MB = 'lots'"):
        paths.cache_mb()


def test_headline_metrics_are_the_speed_sweep_numbers():
    city, off = rs.city_road(length_m=300.0), rs.offroad_road(length_m=300.0)
    h = sweeps.headline_metrics({"city": city, "offroad": off}, "continuous_symmetric", 50.0)
    sp = rs.speed_sweep([50.0], [city, off], ["continuous_symmetric", "conventional"])
    row = sweeps.curve(sp, off.name, "continuous_symmetric").loc[50.0]
    base = sweeps.curve(sp, off.name, "conventional").loc[50.0]
    assert h["offroad_efficiency_rms"] == row["efficiency_rms"] and h["offroad_dlc"] == row["dlc"]
    assert h["offroad_dlc_rel_conventional"] == row["dlc"] / base["dlc"] - 1.0


def test_pareto_front():
    e = np.array([0.0, 1.0, 2.0, 2.0, 1.5, np.nan])
    c = np.array([0.0, -1.0, 0.5, 1.0, -1.0, -5.0])
    # (1.0, -1.0) is beaten by (1.5, -1.0); (2.0, 1.0) by (2.0, 0.5); (0, 0) by (1.5, -1); NaN never on the front
    assert design.pareto_front(e, c).tolist() == [False, False, True, False, True, False]


def test_design_grid_sizes():
    small = sweeps.grid_points(design.design_grid("small"))
    full = sweeps.grid_points(design.design_grid("full"))
    # (5 B x 7 Re + 5 B x 2 laws) x 2 circuits x 4 speeds x 2 roads, and the conventional damper at each speed and road
    assert len(small) == (5 * 7 + 5 * 2) * 2 * 4 * 2 + 4 * 2
    assert {p["circuit"] for p in small if p["damper"] != "conventional"} == {"bridge", "converter"}
    assert sum(p["damper"] == "fixed_re" for p in full) >= 2000
    assert {p["flux_density_t"] for p in full if p["damper"] == "fixed_re"} >= {0.6, 1.8}
    with pytest.raises(ParameterError, match="grid_size = 'huge'"):
        design.design_grid("huge")


def test_killed_library_sweep_resumes_from_its_checkpoint(tmp_path, monkeypatch):
    import os
    import signal
    import subprocess
    import sys
    import time

    grid = {"speed_kmh": [30.0, 40.0, 50.0, 60.0], "damper": "fixed_re", "re_ohm": [20.0, 80.0], "length_m": 400.0}
    code = ("import regen_suspension as rs\n"
            f"rs.sweeps.grid_sweep({grid!r}, checkpoint={str(tmp_path)!r}, chunk_size=1, progress=False)\n")
    proc = subprocess.Popen([sys.executable, "-c", code], start_new_session=True)
    deadline = time.time() + 120
    while time.time() < deadline and len(list(tmp_path.glob("chunk-*.pkl"))) < 2 and proc.poll() is None:
        time.sleep(0.05)
    os.killpg(proc.pid, signal.SIGKILL)
    proc.wait()
    kept = len(list(tmp_path.glob("chunk-*.pkl")))
    assert 2 <= kept < 8, "killed in the middle of the sweep"
    calls = []
    real = sweeps.run_points
    monkeypatch.setattr(sweeps, "run_points", lambda pts, **kw: calls.append(len(pts)) or real(pts, **kw))
    resumed = sweeps.grid_sweep(grid, checkpoint=tmp_path, chunk_size=1, progress=False)
    assert len(calls) == 8 - kept, "only the chunks the killed run had not finished"
    monkeypatch.setattr(sweeps, "run_points", real)
    pd.testing.assert_frame_equal(resumed, sweeps.grid_sweep(grid, progress=False), check_exact=True)


def test_vehicle_model_and_preset_are_grid_dimensions():
    df = sweeps.grid_sweep([{"speed_kmh": 40.0, "damper": "continuous_symmetric", "length_m": 300.0},
                            {"speed_kmh": 40.0, "damper": "continuous_symmetric", "length_m": 300.0,
                             "model": ["quarter"], "preset": ["thesis_car", "city_bus"]}, VEHICLES], progress=False)
    assert (df["error"] == "").all(), df["error"].tolist()
    # the thesis's quarter car named explicitly is the quarter car of a plain point, to the last bit
    plain, named = df.iloc[0], df.iloc[1]
    for k in ("rms_acc_mps2", "wk_rms_acc_mps2", "dlc", "mean_pob_w", "energy_wh_per_km"):
        assert plain[k] == named[k], k
    assert pd.isna(plain["model"]) and named["model"] == "quarter"
    # a vehicle row carries the vehicle's metrics; the bus's corners harvest more with their 8 units
    full = df[df["model"] == "full"].set_index("preset")
    assert (full["total_energy_wh_per_km"] > 0).all() and (full["seat_wk_rms_mps2"] > 0).all()
    assert full.loc["city_bus", "total_energy_wh_per_km"] > 3 * full.loc["thesis_car", "total_energy_wh_per_km"]
    assert (df[df["model"] == "half"]["coherence"].isna()).all() and (full["coherence"] == "isotropic").all()


@pytest.mark.parametrize("point, words", [
    ({"speed_kmh": 40.0, "model": "truck"}, ["model", "'truck'", "quarter", "half", "full"]),
    ({"speed_kmh": 40.0, "preset": "lorry"}, ["preset", "'lorry'", "thesis_car"]),
    ({"speed_kmh": 40.0, "model": "full", "coherence": "gaussian"}, ["coherence", "'gaussian'", "isotropic"]),
    ({"speed_kmh": 40.0, "model": "full", "ms_kg": 300.0}, ["ms_kg", "quarter car"]),
    ({"speed_kmh": 40.0, "model": "half", "sizing": "bigger"}, ["sizing", "'bigger'", "units"]),
])
def test_bad_vehicle_point_is_named(point, words):
    with pytest.raises(ParameterError) as exc:
        sweeps.check_point(point)
    for w in words:
        assert w in str(exc.value)


def test_a_grid_point_can_move_the_seat_of_a_half_or_full_car():
    # the seat dimension: a point's seat_fraction is the preset with its seat there, and only the
    # seat moves (the seat metrics change, the harvest does not: the seat is a read-out, not a load)
    from regen_suspension import vehicles as VH

    pts = [{"speed_kmh": 50.0, "model": "full", "damper": "continuous_symmetric", "length_m": 200.0, "seat_fraction": f}
           for f in (0.1, 0.9)]
    res = sweeps.grid_sweep(pts, progress=False)
    assert (res["error"] == "").all()
    assert res["seat_fraction"].tolist() == [0.1, 0.9]
    a, b = res.iloc[0], res.iloc[1]
    assert abs(a["seat_wk_rms_mps2"] / b["seat_wk_rms_mps2"] - 1) > 0.01
    assert a["total_energy_wh_per_km"] == b["total_energy_wh_per_km"]
    # the same case built by hand
    case = sweeps.point_case(pts[1])
    assert case.model == VH.vehicle_preset("thesis_car", "full").with_seat_at(0.9)
    with pytest.raises(rs.ParameterError, match="seat_fraction = 0.5 set with model = 'quarter'"):
        sweeps.grid_points({"speed_kmh": 50.0, "model": "quarter", "seat_fraction": 0.5})
    with pytest.raises(rs.ParameterError, match=r"seat_fraction = 1.5: must be in \[0, 1\]"):
        sweeps.grid_points({"speed_kmh": 50.0, "model": "half", "seat_fraction": 1.5})
