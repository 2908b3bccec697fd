"""The README as a newcomer meets it: short, its tour runs when pasted in order, what it names exists."""
import os
import re
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
README = (ROOT / "README.md").read_text(encoding="utf-8")


def test_readme_fits_a_sitting_and_names_only_what_exists():
    assert len(README.splitlines()) <= 150, "method notes belong in docs/"
    for path in sorted(set(re.findall(r"`((?:docs|data|tests|lib|notebooks)/[^`*<>]+?)`", README))):
        assert (ROOT / path).exists(), path
    targets = set(re.findall(r"^([a-z-]+):", (ROOT / "Makefile").read_text(), re.M))
    assert set(re.findall(r"`make ([a-z-]+)", README)) <= targets


@pytest.mark.slow
def test_the_tour_runs_when_pasted_in_order(tmp_path):
    code = "\n".join(re.findall(r"```python\n(.*?)```", README, re.S))
    assert "rs.simulate(" in code and "solve_ivp" in code
    script = tmp_path / "tour.py"
    script.write_text(code)
    res = subprocess.run([sys.executable, str(script)], capture_output=True, text=True, timeout=600,
                         env={**os.environ, "MPLBACKEND": "Agg"})
    assert res.returncode == 0, res.stderr[-3000:]
