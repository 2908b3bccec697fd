"""Papermill sweeps (``python -m regen_suspension.workflow.papermill_sweep``): validation, failures, retries, resume, kill."""
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pandas as pd
import pytest

import regen_suspension as rs
from regen_suspension.workflow import papermill_sweep as sweep
from regen_suspension.workflow.batch import NOTEBOOK_DIR

PROBE = Path(__file__).parent / "data" / "sweep_probe.ipynb"


def _spec(tmp_path, name="probe.yaml", **body):
    text = {"notebook": str(PROBE), "output": str(tmp_path / "out"), **body}
    import yaml

    path = tmp_path / name
    path.write_text(yaml.safe_dump(text))
    return path


def _cli(*args, env=None, **kw):
    return subprocess.run([sys.executable, "-m", "regen_suspension.workflow.papermill_sweep", "--no-progress", *map(str, args)],
                          capture_output=True, text=True, env=env, timeout=600, **kw)


def test_misspelt_name_stops_before_any_kernel(tmp_path):
    spec = _spec(tmp_path, parameters={"x": [1.0], "sleeps": [0.0]})
    r = _cli(spec)
    assert r.returncode == 2
    assert "sleeps" in r.stderr and "sleep_s" in r.stderr and "metrics_path" in r.stderr  # the name, and those allowed
    assert not (tmp_path / "out").exists()


@pytest.mark.parametrize("body, words", [
    ({"parameters": {"x": ["two"]}}, ["x = 'two'", "number"]),
    ({"parameters": {"x": [1.0], "out_dir": ["/tmp"]}}, ["out_dir", "set by the runner"]),
    ({"parameters": {"x": [1.0]}, "workers": 0}, ["workers = 0", ">= 1"]),
    ({"parameters": {"x": [1.0]}, "colour": "red"}, ["colour", "allowed"]),
    ({}, ["no cases"]),
])
def test_bad_spec_is_refused_with_its_reason(tmp_path, body, words):
    with pytest.raises((sweep.SpecError, rs.ParameterError, KeyError)) as exc:
        sweep.load_spec(_spec(tmp_path, **body))
    for w in words:
        assert w in str(exc.value)


def test_a_yaml_syntax_error_or_an_unwritable_output_is_one_line_and_exit_2(tmp_path):
    broken = tmp_path / "broken.yaml"
    broken.write_text(f"notebook: {PROBE}\nparameters:\n  x: [1.0, 2.0\n")
    unwritable = _spec(tmp_path, "unwritable.yaml", output="/proc/no-such-folder/out", parameters={"x": [1.0]})
    for spec, words in ((broken, ["broken.yaml", "not valid YAML at line 4", "expected ',' or ']'"]),
                        (unwritable, ["unwritable.yaml", "/proc/no-such-folder/out", "cannot write there"])):
        r = _cli(spec)
        lines = [ln for ln in r.stderr.splitlines() if ln.strip()]
        assert r.returncode == 2 and len(lines) == 1 and lines[0].startswith("error: "), r.stderr
        assert all(w in lines[0] for w in words), lines[0]


def test_a_chapter_spec_is_checked_against_the_notebooks_ranges(tmp_path):
    spec = _spec(tmp_path, notebook="04_energy_regeneration", parameters={"speed_kmh": [50.0, -5.0]})
    with pytest.raises(rs.ParameterError, match=r"case 2 of 2 .*speed_kmh .*= -5: must be > 0"):
        sweep.load_spec(spec)


@pytest.mark.slow  # starts notebook kernels
def test_failures_are_recorded_the_others_finish_and_a_rerun_runs_only_what_failed(tmp_path):
    spec = _spec(tmp_path, parameters={"x": [1.0, 2.0]}, rows=[{"x": 3.0, "fail": True}], workers=2)
    r = _cli(spec)
    assert r.returncode == 1
    assert "1 case(s) failed" in r.stderr and "probe failure at x = 3.0" in r.stderr
    res = pd.read_csv(tmp_path / "out" / "results.csv")
    assert list(res["status"]) == ["ok", "ok", "failed"]
    assert list(res["y"][:2]) == [1.0, 4.0]
    assert "ValueError: probe failure at x = 3.0" in res.loc[2, "error"]
    assert {"case_id", "x", "duration_s", "compute_s", "attempts", "version", "commit"} <= set(res.columns)
    assert res["version"].iloc[0] == "0.1.0" and len(res["commit"].iloc[0]) >= 7
    failed_nb = tmp_path / "out" / "cases" / res.loc[2, "case_id"] / "notebook.ipynb"
    assert "probe failure" in failed_nb.read_text(), "the failed case's executed notebook is kept"
    pids = dict(zip(res["case_id"][:2], res["pid"][:2]))
    again = _cli(spec)
    assert again.returncode == 1 and "2 done before, 1 to run" in again.stdout
    res2 = pd.read_csv(tmp_path / "out" / "results.csv")
    assert dict(zip(res2["case_id"][:2], res2["pid"][:2])) == pids, "finished cases were not run again"


@pytest.mark.slow  # starts notebook kernels
def test_a_changed_notebook_runs_again(tmp_path):
    nb = tmp_path / "probe.ipynb"
    nb.write_bytes(PROBE.read_bytes())
    spec = _spec(tmp_path, notebook=str(nb), parameters={"x": [1.0]})
    assert _cli(spec).returncode == 0
    first = pd.read_csv(tmp_path / "out" / "results.csv")["case_id"][0]
    data = json.loads(nb.read_text())
    data["cells"][-1]["source"] = "print('changed')"
    nb.write_text(json.dumps(data))
    r = _cli(spec)
    assert r.returncode == 0 and "0 done before, 1 to run" in r.stdout
    assert pd.read_csv(tmp_path / "out" / "results.csv")["case_id"][0] != first


@pytest.mark.slow  # starts notebook kernels
def test_killed_sweep_resumes_without_losing_or_repeating_a_case(tmp_path):
    spec = _spec(tmp_path, parameters={"x": [1.0, 2.0, 3.0, 4.0], "sleep_s": [2.0]}, workers=1)
    proc = subprocess.Popen([sys.executable, "-m", "regen_suspension.workflow.papermill_sweep", "--no-progress", str(spec)],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, start_new_session=True)
    cases = tmp_path / "out" / "cases"
    table = tmp_path / "out" / "results.csv"
    deadline = time.time() + 120
    while time.time() < deadline and not table.exists():  # the runner has recorded its first finished case
        time.sleep(0.1)
    os.killpg(proc.pid, signal.SIGKILL)  # the runner, its case process and the kernel: nothing can clean up
    proc.wait()
    done = {p.parent.name: json.loads(p.read_text()) for p in cases.glob("*/status.json")}
    assert 1 <= len(done) < 4
    res = pd.read_csv(table)  # complete, never half a file
    assert len(res) == 4
    # a case whose status the kill beat to the table is 'missing' there, but its status file keeps it
    ok = set(res.loc[res["status"] == "ok", "case_id"])
    assert 1 <= len(ok) and ok <= set(done) and (res["status"] == "missing").sum() == 4 - len(ok)
    r = _cli(spec)
    assert r.returncode == 0 and f"{len(done)} done before, {4 - len(done)} to run" in r.stdout
    res = pd.read_csv(tmp_path / "out" / "results.csv")
    assert list(res["status"]) == ["ok"] * 4 and list(res["y"]) == [1.0, 4.0, 9.0, 16.0]
    for cid, st in done.items():
        assert res.set_index("case_id").loc[cid, "pid"] == st["metrics"]["pid"], "a finished case ran again"


@pytest.mark.slow  # starts notebook kernels
def test_a_worker_runs_its_cases_in_one_process_and_one_that_dies_is_replaced(tmp_path):
    rows = [{"x": 1.0}, {"x": 2.0}, {"x": 3.0, "crash": True}, {"x": 4.0}, {"x": 5.0}]
    r = _cli(_spec(tmp_path, rows=rows, workers=1))  # one worker: the cases run in this order
    assert r.returncode == 1
    res = pd.read_csv(tmp_path / "out" / "results.csv")
    ok = res[res["status"] == "ok"]
    assert list(ok["y"]) == [1.0, 4.0, 16.0, 25.0]
    # a kernel per case; the cases before the crash ran in one case process, those after it in another
    assert ok["pid"].nunique() == 4
    parents = list(ok["ppid"])
    assert parents[0] == parents[1] != parents[2] == parents[3]
    crashed = res.iloc[2]
    # not a kernel start: not retried; its error is the last line its process and kernel printed (its case.log)
    assert crashed["status"] == "failed" and crashed["attempts"] == 1
    assert crashed["error"] == "probe: ending the case process"


def _flaky_kernel(tmp_path, failures: int) -> dict:
    """A kernelspec whose first ``failures`` starts exit at once (a kernel that does not come up)."""
    kdir = tmp_path / "jupyter" / "kernels" / "flaky"
    kdir.mkdir(parents=True)
    script = kdir / "flaky.py"
    script.write_text(
        "import os, sys\n"
        f"count = {str(tmp_path / 'starts')!r}\n"
        "n = int(open(count).read()) if os.path.exists(count) else 0\n"
        "open(count, 'w').write(str(n + 1))\n"
        f"if n < {failures}:\n"
        "    sys.exit(1)\n"
        "os.execv(sys.executable, [sys.executable, '-m', 'ipykernel_launcher'] + sys.argv[1:])\n")
    (kdir / "kernel.json").write_text(json.dumps({"argv": [sys.executable, str(script), "-f", "{connection_file}"],
                                                  "display_name": "flaky", "language": "python"}))
    return dict(os.environ, JUPYTER_PATH=str(tmp_path / "jupyter"))


@pytest.mark.slow  # starts notebook kernels
def test_kernel_start_failures_are_retried_twice(tmp_path):
    env = _flaky_kernel(tmp_path, failures=2)
    spec = _spec(tmp_path, parameters={"x": [5.0]}, kernel="flaky")
    r = _cli(spec, env=env)
    assert r.returncode == 0, r.stderr
    res = pd.read_csv(tmp_path / "out" / "results.csv")
    assert res.loc[0, "status"] == "ok" and res.loc[0, "attempts"] == 3 and res.loc[0, "y"] == 25.0


@pytest.mark.slow  # starts notebook kernels
def test_a_kernel_that_never_starts_fails_after_two_retries(tmp_path):
    env = _flaky_kernel(tmp_path, failures=10)
    spec = _spec(tmp_path, parameters={"x": [5.0]}, kernel="flaky")
    r = _cli(spec, env=env)
    assert r.returncode == 1
    res = pd.read_csv(tmp_path / "out" / "results.csv")
    assert res.loc[0, "attempts"] == 3 and "kernel start failed (attempt 3)" in res.loc[0, "error"]
    assert int((tmp_path / "starts").read_text()) == 3


@pytest.mark.slow  # starts notebook kernels
def test_a_cell_error_is_not_retried(tmp_path):
    spec = _spec(tmp_path, rows=[{"x": 1.0, "fail": True}])
    assert _cli(spec).returncode == 1
    assert pd.read_csv(tmp_path / "out" / "results.csv").loc[0, "attempts"] == 1


@pytest.mark.slow  # starts notebook kernels
def test_the_chapter_4_spec_reproduces_the_notebooks_efficiency_curves(tmp_path):
    spec = sweep.load_spec(NOTEBOOK_DIR / "sweeps" / "ch4_efficiency.yaml")
    assert len(spec.cases) == 8 * 2 * 2  # speeds x road factors x laws
    every = [10.0, 20.0, 30.0, 40.0, 50.0, 60.0, 70.0, 80.0]
    assert sorted({c["speed_kmh"] for c in spec.cases}) == every
    # the notebook's own road (factor 1.0, its Figs. 4.5 and 4.10), both laws, at both ends of the speed range and
    # the thesis's two peak speeds (30 and 40 km/h): 8 kernels. Every other case runs the same cells with other
    # numbers (the other 4 speeds, the factor 1.5); running all 32 took about 150 s of make test's 8 minutes.
    spec.cases = [c for c in spec.cases if c["road_factor"] == 1.0 and c["speed_kmh"] in (10.0, 30.0, 40.0, 80.0)]
    spec.output = tmp_path / "ch4"
    res = sweep.run_sweep(spec, workers=2, progress=False, log=lambda *a: None)
    assert (res["status"] == "ok").all(), res.loc[res["status"] != "ok", "error"].tolist()
    speeds = sorted(res["speed_kmh"].unique())
    assert speeds == [10.0, 30.0, 40.0, 80.0] and len(res) == 8
    # 04_energy_regeneration's speed sweep (its cell 'sp = ...', every speed: the notebook's run kept it) at its seed
    city = rs.city_road(seed=2008)
    off = rs.offroad_road(seed=2008)
    sp = rs.speed_sweep(every, [city, off], ["continuous_asymmetric", "continuous_symmetric"])
    for law in ("continuous_asymmetric", "continuous_symmetric"):
        sub = res[res["damper"] == law].set_index("speed_kmh").sort_index()
        for tag, road in (("city", city), ("offroad", off)):
            nb = rs.sweeps.curve(sp, road.name, law)["efficiency_rms"].loc[speeds]
            got = sub[f"{tag}_efficiency_rms"]
            # the same cases through the same code; the JSON round trip keeps a float's 17 digits:
            # every speed's efficiency is the notebook's exactly
            assert got.tolist() == nb.tolist(), (law, tag)


@pytest.mark.slow  # starts a kernel
def test_a_kernel_stuck_in_its_exit_is_terminated_after_half_the_shutdown_wait():
    from regen_suspension.workflow.ipc_kernel import SHUTDOWN_WAIT_S, IPCKernelManager

    # ipykernel 7.4's control thread can stall a kernel's exit until it is terminated (see ipc_kernel); a kernel
    # whose exit sleeps stands in for it. jupyter_client's default would wait 2.5 s before the SIGTERM.
    km = IPCKernelManager(kernel_name="python3")
    km.start_kernel()
    kc = km.client()
    kc.start_channels()
    try:
        kc.wait_for_ready(timeout=60)
        reply = kc.execute_interactive("import atexit, time\natexit.register(time.sleep, 30)", timeout=60)
        assert reply["content"]["status"] == "ok"
    finally:
        kc.stop_channels()
    t = time.perf_counter()
    km.shutdown_kernel()
    took = time.perf_counter() - t
    assert not km.is_alive()
    # SIGTERM at SHUTDOWN_WAIT_S / 2 = 0.5 s, then the polls (0.02 s) and the reaping; 1.5 s leaves room for a
    # loaded machine and is still under the default's 2.5 s wait before any signal
    assert SHUTDOWN_WAIT_S / 2 <= took < 1.5, took


def test_a_case_process_that_dies_before_its_case_is_reported_with_its_exit_status(tmp_path, monkeypatch):
    dead = tmp_path / "dead.py"
    dead.write_text("import sys\nsys.stderr.write('cannot start\\n')\nsys.exit(3)\n")
    monkeypatch.setattr(sweep, "CHILD", dead)  # a case process that ends before it reads its first job
    spec = sweep.load_spec(_spec(tmp_path, parameters={"x": [1.0, 2.0]}, workers=1))
    res = sweep.run_sweep(spec, progress=False, log=lambda *a: None)
    assert list(res["status"]) == ["failed", "failed"] and list(res["attempts"]) == [1, 1]  # exit 3: not retried
    assert all(e == "the case process ended, exit status 3 (see workers.log)" for e in res["error"])
    assert (tmp_path / "out" / "workers.log").read_text().splitlines() == ["cannot start", "cannot start"]
