"""numba's on-disk cache of this package, keyed by the source that compiled it.

numba checks a cached function only against the one file it is defined in. The physics of
``dampers.py``, ``circuit.py`` and ``model.py`` is compiled into kernels defined in other files, so
with numba's own cache an edited damper law would be served from the old compiled kernel. Here
every compiled function of the package is cached in one folder per *code key*:

    ``<root>/<CODE_KEY>/``, with ``<root>`` = ``REGEN_COMPILED_DIR``, else ``NUMBA_CACHE_DIR``,
    else ``<repository>/runs/.cache/compiled``.

:data:`CODE_KEY` hashes every ``.py`` file of the package, the Python, numba and numpy versions
and the numba settings that change the machine code (:data:`CODEGEN_SETTINGS`). Any edit anywhere in
the package gives a new key, hence an empty folder and a fresh compile: compiled code is never older
than its source, nor compiled under other settings. The key is taken once, when the package is
imported, because it names the code this process runs (a running kernel keeps the functions it
imported; restart it after an edit). The same key is part of
:func:`regen_suspension.paths.source_key`, which keys the cached results.

Processes on one machine share the folder (numba writes each cache file to a temporary name and
renames it, so concurrent readers and writers are safe on a local disk). The large kernels compile
under a lock in the folder (:func:`ensure_compiled`): processes started together wait for the first
one's compile and load it, instead of each compiling the same code (three processes at once on an
empty folder, measured: one compiles, 22.6 CPU-s; the two others wait and load, 1.6 CPU-s each); a Dask worker started with
another source computes another key and so never reads this one. The :data:`KEEP` most recently
written key folders are kept, older ones removed.
"""
from __future__ import annotations

import functools
import hashlib
import os
import shutil
import sys
import tempfile
from pathlib import Path

import numba
import numpy
from numba.core import caching
from numba.core.dispatcher import Dispatcher

try:
    import fcntl
except ImportError:  # not on Windows: compile unlocked there
    fcntl = None

PACKAGE_DIR = Path(__file__).resolve().parent
KEEP = 6  #: key folders kept under the root (an older checkout's kernels are recompiled if it comes back)
ROOT_ENV = "REGEN_COMPILED_DIR"


#: numba's settings (``numba.config``, from the environment's ``NUMBA_*`` variables) that change the machine code the
#: same source compiles to. numba's own cache index keys only the signature and the CPU: code compiled once under
#: ``NUMBA_ENABLE_PROFILING=1`` was served from the shared folder to every later process without it, and integrated
#: the library grid 1.6-1.7 times slower (3 alternating runs); ``NUMBA_OPT=0`` would serve unoptimised code alike.
CODEGEN_SETTINGS = ("OPT", "ENABLE_PROFILING", "DEBUGINFO_DEFAULT", "BOUNDSCHECK", "CPU_NAME", "CPU_FEATURES",
                    "ENABLE_AVX", "LOOP_VECTORIZE", "SLP_VECTORIZE", "EXTEND_VARIABLE_LIFETIMES")


def code_key(package_dir: Path = PACKAGE_DIR) -> str:
    """Hash of every ``.py`` file under ``package_dir``, of the Python, numba and numpy versions and of numba's
    :data:`CODEGEN_SETTINGS`."""
    h = hashlib.sha256()
    for version in (sys.version, numba.__version__, numpy.__version__):
        h.update(version.encode() + b"\0")
    for name in CODEGEN_SETTINGS:
        h.update(f"{name}={getattr(numba.config, name, None)!r}".encode() + b"\0")
    for f in sorted(p for p in package_dir.rglob("*.py") if "__pycache__" not in p.parts):
        h.update(str(f.relative_to(package_dir)).encode() + b"\0")
        h.update(f.read_bytes())
    return h.hexdigest()[:16]


#: the key of the code this process imported
CODE_KEY = code_key()


def compiled_root() -> Path:
    """Folder holding one subfolder of compiled code per code key (see the module docstring)."""
    env = os.environ.get(ROOT_ENV) or os.environ.get("NUMBA_CACHE_DIR")
    if env:
        return Path(env).resolve()
    return PACKAGE_DIR.parents[1] / "runs" / ".cache" / "compiled"


def compiled_dir() -> Path:
    """This process's compiled-code folder: ``compiled_root() / CODE_KEY``."""
    return compiled_root() / CODE_KEY


def _prune(root: Path, keep: int = KEEP) -> None:
    """Remove all but the ``keep`` most recently written key folders under ``root``."""
    try:
        folders = sorted((d for d in root.iterdir() if d.is_dir() and len(d.name) == len(CODE_KEY)),
                         key=lambda d: d.stat().st_mtime, reverse=True)
    except OSError:
        return
    for d in folders[keep:]:
        if d.name != CODE_KEY:
            shutil.rmtree(d, ignore_errors=True)


class KeyedLocator(caching._CacheLocator):
    """numba cache locator for the functions of this package: the folder and the stamp are the code key.

    Claims every function whose source file lies in the package (numba's other locators, which
    key a function to its own file only, are never reached for them) and no other function.
    """

    def __init__(self, py_func, py_file, path: Path):
        self._py_file = py_file
        self._lineno = py_func.__code__.co_firstlineno
        self._cache_path = str(path)

    def get_cache_path(self):
        return self._cache_path

    def get_source_stamp(self):
        return CODE_KEY

    def get_disambiguator(self):
        return str(self._lineno)

    @classmethod
    def from_function(cls, py_func, py_file):
        try:
            here = Path(py_file).resolve()
            inside = here.is_relative_to(PACKAGE_DIR) or here in _CLAIMED
        except (OSError, ValueError):
            inside = False
        if not inside:
            return None
        return cls(py_func, py_file, cache_folder())


_CLAIMED: set = set()


def claim(path) -> None:
    """Cache the functions of the source file ``path`` (outside the package, written from it) here too."""
    _CLAIMED.add(Path(path).resolve())


@functools.cache
def cache_folder() -> Path:
    """The keyed folder this process writes to: :func:`compiled_dir`, or one under the temporary folder.

    Created if missing (then older key folders are pruned). Raises RuntimeError when neither can be
    written.
    """
    fallback = Path(tempfile.gettempdir()) / f"regen-suspension-compiled-{getattr(os, 'getuid', lambda: 0)()}" / CODE_KEY
    for path in (compiled_dir(), fallback):
        try:
            new = not path.is_dir()
            path.mkdir(parents=True, exist_ok=True)
            probe = path / f".probe-{os.getpid()}"
            probe.touch()
            probe.unlink()
        except OSError:
            continue
        if new:
            _prune(path.parent)
        return path
    raise RuntimeError(f"cannot write numba's compiled cache at {compiled_dir()} nor at {fallback}: "
                       f"set {ROOT_ENV} to a writable folder")


def ensure_compiled(dispatcher, *args, name: str | None = None) -> None:
    """Compile, or load, ``dispatcher`` for the types of ``args`` under a lock in the keyed folder.

    Processes started together (the test workers, a notebook's kernel, the cases of a sweep) would
    each compile the same kernel at once: seconds to tens of seconds of one core each, for one
    result. Under the lock (``<keyed folder>/.<name>.lock``, ``fcntl.flock``: released when the
    process exits, however it exits) the first compiles and writes the cache; the others then load
    what it wrote. ``args`` should make the call cheap (a kernel with no work): the lock is held for
    the call. A dispatcher this process has already compiled takes no lock; where locking is not
    available it compiles unlocked.
    """
    if compiled(dispatcher):
        return
    fh = None
    if fcntl is not None:
        try:
            fh = open(cache_folder() / f".{name or dispatcher.py_func.__name__}.lock", "a+")
        except OSError:
            fh = None
    if fh is None:
        dispatcher(*args)
        return
    with fh:
        fcntl.flock(fh, fcntl.LOCK_EX)
        try:
            if not compiled(dispatcher):
                dispatcher(*args)
        finally:
            fcntl.flock(fh, fcntl.LOCK_UN)


def compiled(dispatcher) -> bool:
    """True where ``dispatcher`` has code in this process (or is a plain function: numba switched off)."""
    return not isinstance(dispatcher, Dispatcher) or bool(dispatcher.signatures)


def install() -> None:
    """Put :class:`KeyedLocator` first in numba's locators (once); called when the package is imported."""
    if KeyedLocator not in caching.CacheImpl._locator_classes:
        caching.CacheImpl._locator_classes.insert(0, KeyedLocator)


def dispatchers() -> list:
    """Every cached numba function of the package that this process has imported."""
    seen, out = set(), []
    for name, module in list(sys.modules.items()):
        if module is None or not name.startswith(__package__):
            continue
        values = list(vars(module).values())
        for v in list(values):
            if isinstance(v, dict):
                values.extend(v.values())
        for obj in values:
            if isinstance(obj, Dispatcher) and id(obj) not in seen and obj._cache.__class__.__name__ != "NullCache":
                seen.add(id(obj))
                out.append(obj)
    return out


def relocate(root) -> int:
    """Cache every imported compiled function of the package under ``root / CODE_KEY`` from now on.

    For processes (Dask workers) that import the package before they are told where to cache. Sets
    ``REGEN_COMPILED_DIR`` for this process and returns how many functions were moved.
    """
    os.environ[ROOT_ENV] = str(root)
    cache_folder.cache_clear()
    fns = dispatchers()
    for fn in fns:
        fn.enable_caching()
    return len(fns)


install()
