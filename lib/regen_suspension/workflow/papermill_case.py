"""One case of a papermill sweep, run as a script in its own process (see :mod:`regen_suspension.workflow.papermill_sweep`).

Run by path, not with ``-m``: importing the package would load numba, scipy and pandas, which this
process does not need (the kernel it starts imports what the notebook uses). It uses only the
standard library and papermill, and prints one line ``SWEEP-RESULT {json}`` at the end.

Exit status: 0 ok, 1 the notebook failed (a cell raised; not retried), 75 the kernel did not start
(retried by the runner).
"""
import json
import os
import sys
import tempfile
from pathlib import Path

EXIT_KERNEL_START = 75
KERNEL_START_ERRORS = ("Kernel didn't respond", "Kernel died before replying", "Address already in use",
                       "Kernel failed to start", "Failed to start kernel")
METRICS_TAG = "metrics"


def write_atomic(path: Path, text: str) -> None:
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    with os.fdopen(fd, "w", encoding="utf-8") as fh:
        fh.write(text)
        fh.flush()
        os.fsync(fh.fileno())
    os.chmod(tmp, 0o644)
    os.replace(tmp, path)


def trimmed(notebook: Path) -> dict:
    """The notebook up to and including its first cell tagged ``metrics``."""
    nb = json.loads(notebook.read_text(encoding="utf-8"))
    for i, cell in enumerate(nb["cells"]):
        if METRICS_TAG in cell.get("metadata", {}).get("tags", []):
            nb["cells"] = nb["cells"][: i + 1]
            return nb
    raise ValueError(f"{notebook.name} has no cell tagged '{METRICS_TAG}'")


def cells_ran(executed: Path) -> int:
    try:
        nb = json.loads(executed.read_text())
    except (OSError, ValueError):
        return 0
    return sum(c.get("execution_count") is not None for c in nb["cells"] if c["cell_type"] == "code")


def compute_s(executed: Path):
    """The notebook's own compute: the sum of its cells' run times as papermill records them."""
    try:
        nb = json.loads(executed.read_text())
    except (OSError, ValueError):
        return None
    return float(sum((c.get("metadata", {}).get("papermill", {}).get("duration") or 0.0) for c in nb["cells"]))


def main(job_file: str) -> int:
    import papermill as pm
    from ipc_kernel import IPCKernelManager  # its sibling module: this script runs without the package

    job = json.loads(Path(job_file).read_text())
    folder = Path(job["folder"])
    notebook = Path(job["notebook"])
    final, partial = folder / "notebook.ipynb", folder / ".notebook.ipynb.partial"
    source = notebook
    if job["cells"] == "headline":
        source = folder / ".source.ipynb"
        write_atomic(source, json.dumps(trimmed(notebook)))
    params = dict(job["params"], out_dir=str(folder), metrics_path=str(folder / "metrics.json"))
    result, code = {"status": "ok", "error": ""}, 0
    try:  # papermill runs the kernel in cwd (it changes this process's directory: one case per process)
        pm.execute_notebook(str(source), str(partial), parameters=params, kernel_name=job["kernel"],
                            cwd=str(notebook.parent), progress_bar=False, execution_timeout=job["timeout_s"],
                            kernel_manager_class=IPCKernelManager)
    except pm.PapermillExecutionError as exc:  # a cell of the notebook raised: final
        result, code = {"status": "failed", "error": f"cell {exc.exec_count}: {exc.ename}: {exc.evalue}"[:2000]}, 1
    except Exception as exc:  # noqa: BLE001 - classified: did the kernel start at all?
        text = f"{type(exc).__name__}: {exc}"
        start = any(s in text for s in KERNEL_START_ERRORS) or cells_ran(partial) == 0
        result, code = {"status": "failed", "error": text[:2000]}, (EXIT_KERNEL_START if start else 1)
    result["compute_s"] = None
    if partial.is_file():
        result["compute_s"] = compute_s(partial)
        os.replace(partial, final)  # kept also when a cell failed: it holds the traceback
    print("SWEEP-RESULT " + json.dumps(result), flush=True)
    return code


if __name__ == "__main__":
    sys.exit(main(sys.argv[1]))
