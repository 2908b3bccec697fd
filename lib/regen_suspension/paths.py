"""Where the workbook reads its data and writes its outputs, whatever the working directory.

* :func:`repo_root` - the repository this package is installed from (editable install), found from
  this file; ``REGEN_REPO_DIR`` overrides.
* :func:`data_dir` - ``data/`` of the repository (``REGEN_DATA_DIR`` overrides).
* :func:`runs_dir` - ``runs/`` of the repository (``REGEN_RUNS_DIR`` overrides): every figure under
  ``runs/figures``, every table as CSV directly in ``runs/``.
* :func:`cache_dir` - ``runs/.cache`` (``REGEN_CACHE_DIR`` overrides): results kept between runs,
  keyed by :func:`source_key`; past :data:`CACHE_MB` of them the least recently used go
  (:func:`prune_results`). The compiled code lives apart, under ``runs/.cache/compiled/<code key>``
  (:mod:`regen_suspension.jit_cache`).
* :func:`output_dir` - a notebook's ``out_dir`` parameter resolved: ``""`` is :func:`runs_dir`, a
  relative path is taken from the repository root, never from the notebook's folder.
"""
from __future__ import annotations

import contextlib
import hashlib
import json
import math
import os
import pickle
import tempfile
import time
from importlib import metadata
from pathlib import Path

from .jit_cache import CODE_KEY


FIGURE_FORMATS = ("png", "svg", "pdf")


def check_formats(formats) -> tuple:
    """``"png"``, ``"png,svg"`` or a list of them -> a tuple that always starts with ``"png"``.

    Raises ValueError naming the unknown format and the allowed ones.
    """
    if not isinstance(formats, (str, list, tuple)):
        raise ValueError(f"figure_formats = {formats!r}: must be a string such as 'png' or 'png,pdf'")
    items = [f.strip().lower() for f in (formats.split(",") if isinstance(formats, str) else formats) if f.strip()]
    bad = sorted(set(items) - set(FIGURE_FORMATS))
    if bad:
        raise ValueError(f"figure_formats = {formats!r}: unknown format(s) {bad}; allowed: {', '.join(FIGURE_FORMATS)}, "
                         "separated by commas")
    return ("png",) + tuple(f for f in dict.fromkeys(items) if f != "png")


def repo_root() -> Path:
    """The repository root (the folder holding ``lib/``, ``data/``, ``notebooks/``)."""
    env = os.environ.get("REGEN_REPO_DIR")
    return Path(env).resolve() if env else Path(__file__).resolve().parents[2]


def data_dir() -> Path:
    """The repository's ``data/`` folder (``REGEN_DATA_DIR`` overrides)."""
    env = os.environ.get("REGEN_DATA_DIR")
    d = Path(env) if env else repo_root() / "data"
    if not d.is_dir():
        raise FileNotFoundError(f"data folder not found at {d}; set REGEN_DATA_DIR to the repository's data/")
    return d


def runs_dir() -> Path:
    """The repository's ``runs/`` folder (``REGEN_RUNS_DIR`` overrides); not created here."""
    env = os.environ.get("REGEN_RUNS_DIR")
    return Path(env).resolve() if env else repo_root() / "runs"


def cache_dir() -> Path:
    """Folder of cached results (``REGEN_CACHE_DIR`` overrides; default ``runs/.cache``); not created here."""
    env = os.environ.get("REGEN_CACHE_DIR")
    return Path(env).resolve() if env else runs_dir() / ".cache"


def output_dir(out_dir: str | os.PathLike = "") -> Path:
    """A notebook's output folder, created: ``""`` is :func:`runs_dir`; relative paths start at the repo root."""
    d = Path(out_dir) if str(out_dir) else runs_dir()
    if not d.is_absolute():
        d = repo_root() / d
    d.mkdir(parents=True, exist_ok=True)
    return d


def writable_dir(path, what: str = "--out") -> Path:
    """``path`` created if needed and checked writable; a ValueError names ``what``, the path and the reason."""
    d = Path(path)
    try:
        d.mkdir(parents=True, exist_ok=True)
        tempfile.TemporaryFile(dir=d).close()
    except OSError as exc:
        raise ValueError(f"{what} {d}: cannot write there ({exc.strerror or exc}); give a folder you can write to") from None
    return d


def notebook_dir() -> Path:
    """The repository's ``notebooks/`` folder."""
    return repo_root() / "notebooks"


def save_table(df, out_dir, name: str) -> Path:
    """Write ``df`` as ``out_dir/name.csv`` atomically (a reader never sees half a file)."""
    d = Path(out_dir)
    d.mkdir(parents=True, exist_ok=True)
    path = d / f"{name}.csv"
    fd, tmp = tempfile.mkstemp(dir=d, suffix=".csv.tmp")
    os.close(fd)
    df.to_csv(tmp)
    os.replace(tmp, path)
    return path


def source_key() -> str:
    """Key of cached results: the package's code key, the data files and the numerical libraries' versions.

    The code part is :data:`regen_suspension.jit_cache.CODE_KEY`, taken when the package was imported
    (the code this process runs, and the key of its compiled cache); the data files are read now.
    """
    h = hashlib.sha256(CODE_KEY.encode())
    for name in ("scipy", "pandas"):
        h.update(f"|{name}={metadata.version(name)}".encode())
    for f in sorted(p for p in data_dir().iterdir() if p.is_file()):
        h.update(f.name.encode())
        h.update(f.read_bytes())
    return h.hexdigest()[:16]


@contextlib.contextmanager
def computing(path):
    """Hold an exclusive advisory lock on ``<path>.lock`` while a cached result is computed.

    Two notebooks that need the same cached result at once (``make run`` runs two chapters side
    by side) would otherwise both compute it: the second now waits for the first and then reads
    its file. The operating system drops the lock when its holder exits, so a killed run never
    blocks the next one. Without ``fcntl`` (not POSIX) the block runs unlocked.
    """
    try:
        import fcntl
    except ImportError:  # pragma: no cover - not POSIX
        yield
        return
    lock = Path(f"{path}.lock")
    lock.parent.mkdir(parents=True, exist_ok=True)
    with open(lock, "a") as fh:
        fcntl.flock(fh, fcntl.LOCK_EX)
        try:
            yield
        finally:
            fcntl.flock(fh, fcntl.LOCK_UN)


def busy(path) -> bool:
    """True while another process computes the cached result at ``path`` (holds its :func:`computing` lock).

    Never waits. False where the file is there already, or where locking is not available.
    """
    try:
        import fcntl
    except ImportError:  # pragma: no cover - not POSIX
        return False
    path = Path(path)
    lock = Path(f"{path}.lock")
    if path.is_file() or not lock.is_file():
        return False
    with open(lock, "a") as fh:
        try:
            fcntl.flock(fh, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            return True
        fcntl.flock(fh, fcntl.LOCK_UN)
    return False


#: results kept in :func:`cache_dir`, MB (``REGEN_CACHE_MB`` overrides). Every edit of the package is a new key,
#: and one ``make run`` keeps about 15 MB (13 of them the comparison studies): past this, the least recently
#: used results are removed (:func:`prune_results`)
CACHE_MB = 1000.0


def cache_mb() -> float:
    """:data:`CACHE_MB`, or ``REGEN_CACHE_MB`` where it is set (a number > 0)."""
    text = os.environ.get("REGEN_CACHE_MB", "")
    if not text:
        return CACHE_MB
    try:
        value = float(text)
    except ValueError:
        value = math.nan
    if not value > 0.0:
        raise ValueError(f"REGEN_CACHE_MB = {text!r}: must be a number of MB > 0")
    return value


def prune_results(folder, cap_mb: float | None = None, spare=None) -> list[Path]:
    """Remove the least recently used results (``*.pkl`` in ``folder``) until they take at most ``cap_mb``.

    A result's last use is its access time: :func:`cached_pickle` sets it when it loads one (the
    modification time stays the time it was written).
    ``spare`` (a path) is never removed: the result just written. Sweep checkpoints (folders), the
    compiled code and the empty lock files stay. Returns the removed files.
    """
    cap = (cache_mb() if cap_mb is None else float(cap_mb)) * 1e6
    files = []
    for f in Path(folder).glob("*.pkl"):
        try:
            st = f.stat()
        except FileNotFoundError:  # removed by another process meanwhile
            continue
        files.append((max(st.st_atime_ns, st.st_mtime_ns), st.st_size, f))
    total = sum(size for _, size, _ in files)
    removed = []
    for _, size, f in sorted(files, key=lambda item: item[0]):
        if total <= cap:
            break
        if spare is not None and f == Path(spare):
            continue
        try:
            f.unlink()
        except FileNotFoundError:
            pass
        total -= size
        removed.append(f)
    return removed


def cached_pickle(path, compute, keep=lambda result: True):
    """The object pickled at ``path``, or ``compute()`` kept there when ``keep(result)`` is true.

    A damaged or foreign file is computed again, never trusted. While this process computes,
    another one asking for the same ``path`` waits for the file (:func:`computing`). A loaded file
    is marked used (its access time), and a new one is kept within :data:`CACHE_MB`
    (:func:`prune_results`).
    """
    path = Path(path)

    def stored():
        if path.is_file():
            try:
                with open(path, "rb") as fh:
                    result = pickle.load(fh)
            except Exception:
                return False, None
            with contextlib.suppress(OSError):  # its last use, for prune_results; mtime: when it was written
                os.utime(path, ns=(time.time_ns(), path.stat().st_mtime_ns))
            return True, result
        return False, None

    found, result = stored()
    if found:
        return result
    with computing(path):
        found, result = stored()
        if not found:
            result = compute()
            if keep(result):
                write_atomic(path, pickle.dumps(result, protocol=pickle.HIGHEST_PROTOCOL))
                prune_results(path.parent, spare=path)
    return result


def write_atomic(path, data: str | bytes) -> Path:
    """Write ``data`` to ``path`` atomically (temporary file in the same folder, fsync, rename)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    try:
        with os.fdopen(fd, "wb") as fh:
            fh.write(data.encode("utf-8") if isinstance(data, str) else data)
            fh.flush()
            os.fsync(fh.fileno())
        os.chmod(tmp, 0o644)  # mkstemp makes it private
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
    return path


def write_metrics(metrics_path, metrics: dict) -> Path | None:
    """A notebook's headline numbers as JSON at ``metrics_path`` (its parameter; ``""`` writes nothing).

    Written atomically; numpy scalars become plain numbers and NaN becomes null. Returns the path.
    """
    if not str(metrics_path):
        return None

    def plain(v):
        if hasattr(v, "item"):
            v = v.item()
        if isinstance(v, float) and not math.isfinite(v):
            return None
        return v

    text = json.dumps({str(k): plain(v) for k, v in metrics.items()}, indent=1, sort_keys=True)
    return write_atomic(Path(metrics_path), text + "\n")
