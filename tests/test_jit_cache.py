"""Compiled code is never older than its source.

numba keys a cached function to its own file only; the package's physics is compiled into kernels of
other files. :mod:`regen_suspension.jit_cache` keys the whole compiled cache to the package's
source. Here a copy of the package is edited (a damper law, the circuit, the model) and a new
process must compute the edited physics, which a run of the same edited source with numba switched
off (the interpreter runs exactly the source) tells independently.
"""
import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from regen_suspension import jit_cache, paths

PACKAGE = Path(jit_cache.__file__).resolve().parent

PROBE = """
import json
import regen_suspension as rs
from regen_suspension import jit_cache, paths
out = {{}}
for name, damper in {dampers}.items():
    damper = eval(damper, {{"rs": rs}})
    run = rs.simulate(rs.SineRoad(0.01, 1.5), damper, duration_s=2.0)
    out[name] = {{"peak_force_n": float(run.df.force_n.abs().max()), "rms_acc_mps2": float((run.df.as_mps2 ** 2).mean() ** 0.5)}}
    if {sweeps}:
        out[name]["sweep_cached"] = float(rs.sine_sweep([1.5], 0.01, damper, cache=True).iloc[0]["peak_acc_mps2"])
        out[name]["sweep_fresh"] = float(rs.sine_sweep([1.5], 0.01, damper).iloc[0]["peak_acc_mps2"])
print(json.dumps(out | {{"code_key": jit_cache.CODE_KEY, "source_key": paths.source_key(),
                  "cache_path": getattr(getattr(rs.integrator.run_one, "_cache", None), "_cache_path", "")}}))
"""

#: the dampers the probe runs, by name
DAMPERS = {"linear": "rs.linear()", "fixed_re": "rs.fixed_re(10.0)"}
#: (file, the line as it stands, the edited line, the damper of DAMPERS whose result the edit moves)
EDITS = {
    "damper law": ("dampers.py", "    return p[L.C_LIN] * zd\n", "    return 2.0 * p[L.C_LIN] * zd\n", "linear"),
    # the fixed-Re damper without inductance (the probe's) has its own force line (fixed_damper_force)
    "circuit": ("circuit.py", "    return p[L.C_SHUNT] * zd, target, i, re, mode, 0.0\n",
                "    return 2.0 * p[L.C_SHUNT] * zd, target, i, re, mode, 0.0\n", "fixed_re"),
    "model": ("model.py", "    fs = p[L.KS] * (zb - xu)\n", "    fs = 2.0 * p[L.KS] * (zb - xu)\n", "linear"),
}


def _probe(tree: Path, env: dict, sweeps: bool = True) -> dict:
    env = dict(os.environ, PYTHONPATH=str(tree / "lib"), REGEN_REPO_DIR=str(tree), **env)
    env.pop("REGEN_DATA_DIR", None)
    res = subprocess.run([sys.executable, "-c", PROBE.format(dampers=DAMPERS, sweeps=sweeps)], env=env, cwd=tree,
                         capture_output=True, text=True, timeout=600)
    assert res.returncode == 0, res.stderr[-3000:]
    return json.loads(res.stdout.strip().splitlines()[-1])


def _copy(root: Path) -> Path:
    """A copy of the package and the data under ``root``, without any compiled files of its own."""
    shutil.copytree(PACKAGE, root / "lib" / PACKAGE.name, ignore=shutil.ignore_patterns("__pycache__"))
    shutil.copytree(paths.data_dir(), root / "data")
    return root


def test_numba_settings_that_change_the_machine_code_give_another_key():
    # the key a process under each setting computes (numba reads NUMBA_* once, at its import: a process each)
    code = "from regen_suspension import jit_cache; print(jit_cache.CODE_KEY)"
    env = {k: v for k, v in os.environ.items() if not k.startswith("NUMBA_")}
    keys = {}
    for setting in ("", "NUMBA_OPT=0", "NUMBA_ENABLE_PROFILING=1"):
        extra = dict([setting.split("=")]) if setting else {}
        out = subprocess.run([sys.executable, "-c", code], env=env | extra, capture_output=True, text=True, check=True)
        keys[setting] = out.stdout.split()[-1]
    assert len(set(keys.values())) == 3, keys
    # and one process's key is the next one's under the same settings (this process's environment)
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.split()[-1] == jit_cache.CODE_KEY


def test_the_locator_claims_the_package_and_nothing_else():
    from regen_suspension import integrator, unrolled

    assert integrator.run_one._cache._cache_path == str(jit_cache.compiled_dir())
    # the unrolled loops, written outside the package into the keyed folder, are claimed too
    assert unrolled.runs()[(1, 1)]._cache._cache_path == str(jit_cache.compiled_dir())
    assert jit_cache.compiled_dir().name == jit_cache.CODE_KEY
    assert jit_cache.KeyedLocator.from_function(json.dumps, json.__file__) is None


def _set(tree: Path, what: str, edited: bool) -> None:
    """Apply (or undo) one edit of :data:`EDITS` in the copy ``tree``."""
    name, line, new, _ = EDITS[what]
    source = tree / "lib" / PACKAGE.name / name
    text = source.read_text()
    old, repl = (line, new) if edited else (new, line)
    assert text.count(old) == 1, f"the probe's line is no longer in {name}: update EDITS"
    source.write_text(text.replace(old, repl))


@pytest.mark.slow
def test_an_edit_of_the_physics_is_computed_by_the_next_process(tmp_path):
    """Each of three files edited: a new key each time, and the next process computes all three edits.

    The edited source compiles once (the three edits together); the interpreter runs the same
    source, and with each edit undone in turn, so a compiled piece that missed any one edit would
    disagree with the interpreter by the size of that edit (more than 1 %, checked below).
    """
    tree = _copy(tmp_path / "tree")
    pkg = tree / "lib" / PACKAGE.name
    # the compiled root holds what this process compiled for the unedited source (copied there)
    compiled = tmp_path / "compiled"
    shutil.copytree(jit_cache.compiled_dir(), compiled / jit_cache.CODE_KEY)
    env = {"REGEN_COMPILED_DIR": str(compiled), "REGEN_CACHE_DIR": str(tmp_path / "results")}
    before = _probe(tree, env)
    assert before["code_key"] == jit_cache.CODE_KEY == jit_cache.code_key(pkg), "an unedited copy has this package's key"
    assert before["cache_path"] == str(compiled / jit_cache.CODE_KEY)
    keys = [before["code_key"]]
    for what in EDITS:  # every file's edit alone gives a key of its own
        _set(tree, what, True)
        keys.append(jit_cache.code_key(pkg))
        _set(tree, what, False)
    assert len(set(keys)) == len(keys) and jit_cache.code_key(pkg) == keys[0], keys
    for what in EDITS:
        _set(tree, what, True)
    after = _probe(tree, env)
    interpreted = _probe(tree, env | {"NUMBA_DISABLE_JIT": "1"}, sweeps=False)
    assert after["code_key"] not in keys and after["source_key"] != before["source_key"]
    assert after["cache_path"] == str(compiled / after["code_key"]), "a new folder for the new source"
    for name in DAMPERS:
        b, a, i = before[name], after[name], interpreted[name]
        for k in ("peak_force_n", "rms_acc_mps2"):
            assert abs(a[k] / b[k] - 1.0) > 0.01, (name, k, b[k], a[k])  # the edits double forces: far more than 1 %
            # compiled against interpreted arithmetic of the same source (libm, operation order): 1e-9
            assert a[k] == pytest.approx(i[k], rel=1e-9), (name, k)
        # the results cache files the edited physics under the edited key, never the old numbers
        assert a["sweep_cached"] == a["sweep_fresh"] != b["sweep_fresh"], name
    for what, (_, _, _, name) in EDITS.items():  # each edit is seen in the result the compiled run matched
        _set(tree, what, False)
        without = _probe(tree, env | {"NUMBA_DISABLE_JIT": "1"}, sweeps=False)[name]
        _set(tree, what, True)
        for k in ("peak_force_n", "rms_acc_mps2"):
            assert abs(without[k] / interpreted[name][k] - 1.0) > 0.01, (what, name, k, without[k], interpreted[name][k])


@pytest.mark.slow
def test_a_second_process_waits_for_the_first_compile_instead_of_compiling_too(tmp_path):
    """While one process holds a kernel's compile lock, another that needs the kernel waits, then runs."""
    import fcntl
    import time

    lock = jit_cache.cache_folder() / ".run_1_1.lock"  # the quarter car's loop (unrolled.runs)
    script = ("import regen_suspension as rs\n"
              "print(float(rs.simulate(rs.SineRoad(0.01, 1.5), rs.linear(), duration_s=1.0).df.xs_m.abs().max()))\n")
    with open(lock, "a+") as fh:
        fcntl.flock(fh, fcntl.LOCK_EX)
        proc = subprocess.Popen([sys.executable, "-c", script], stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                                text=True, env=dict(os.environ, REGEN_COMPILED_DIR=str(jit_cache.compiled_root())))
        # unlocked, the run loads the compiled kernel and ends in about 2 s; 8 s later it must still be waiting
        time.sleep(8.0)
        waiting = proc.poll() is None
        fcntl.flock(fh, fcntl.LOCK_UN)
    out, err = proc.communicate(timeout=600)
    assert waiting, "the second process did not wait for the lock"
    assert proc.returncode == 0, err[-3000:]
    assert float(out.strip().splitlines()[-1]) > 0.0  # and, the lock released, it ran
