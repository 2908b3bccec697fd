"""Dask workers for :func:`regen_suspension.sweeps.grid_sweep`: ``grid_sweep(grid, executor=dask_executor(client))``."""
from __future__ import annotations

import os

from distributed.diagnostics.plugin import WorkerPlugin

import numba

from .. import integrator, jit_cache, unrolled
from ..sweeps import run_points


class NumbaWorkerSetup(WorkerPlugin):
    """Prepare each worker once, before its first task.

    * the compiled cache: by default the worker uses the folder every process of this package uses,
      ``<compiled root>/<code key>`` (:mod:`regen_suspension.jit_cache`), so a worker on the same
      machine loads what the client compiled. The code key is computed by the worker from the
      source *it* imported: a worker running other source has another key and never reads this
      folder. ``cache_root`` puts the key folders elsewhere (``<cache_root>/<code key>``);
    * ``NUMBA_THREADING_LAYER``: the package's pin (GNU OpenMP, thread-safe);
    * imports the package and runs one short case, so that each worker compiles (or loads) the
      integrator and the metrics once, not in every task. Each task then runs its chunk on one
      numba thread: the cluster provides the parallelism.
    """

    name = "regen-suspension-numba"
    idempotent = True

    def __init__(self, cache_root: str | None = None):
        self.cache_root = None if cache_root is None else str(cache_root)

    def setup(self, worker):
        os.environ.setdefault("NUMBA_THREADING_LAYER", "omp")
        if self.cache_root is not None:
            jit_cache.relocate(self.cache_root)
        run_points([{"speed_kmh": 50.0, "length_m": 100.0}], numba_threads=1)  # compile or load, once


def worker_state() -> dict:
    """What a worker has: its compiled-cache folder, numba's threading layer and the integrators' use.

    ``signatures`` maps each integrator the worker has used (each model shape's one-case loop, which
    recorded and streamed runs call, and the generic kernel) to its number of compiled
    signatures; ``cache_hits`` and
    ``cache_misses`` count, over the same functions, the signatures loaded from the compiled cache
    and those compiled here.
    """
    loops = {f"run_{nb}_{nw}": fn for (nb, nw), fn in unrolled.runs().items()} | {"generic": integrator.run_one}
    used = {k: fn for k, fn in loops.items() if fn.signatures}
    return {"code_key": jit_cache.CODE_KEY, "compiled_dir": str(jit_cache.compiled_dir()),
            "cache_path": unrolled.runs()[(1, 1)]._cache._cache_path,
            "threading_layer": numba.config.THREADING_LAYER,
            "signatures": {k: len(fn.signatures) for k, fn in used.items()},
            "cache_hits": sum(sum(fn._cache_hits.values()) for fn in used.values()),
            "cache_misses": sum(sum(fn._cache_misses.values()) for fn in used.values()),
            "pid": os.getpid()}


def dask_executor(client, cache_root=None):
    """A ``concurrent.futures`` executor on a Dask cluster, with its workers prepared for sweeps.

    Registers :class:`NumbaWorkerSetup` on every worker (the compiled cache
    keyed by the worker's own source, under ``cache_root`` if given, else where every process of the
    package keeps it; the pinned threading layer; one compile or load per worker) and returns
    ``client.get_executor(pure=False)``: tasks with random inputs must never be taken for one
    another. Pass the result to :func:`~regen_suspension.sweeps.grid_sweep`.
    """
    client.register_plugin(NumbaWorkerSetup(None if cache_root is None else str(cache_root)))
    return client.get_executor(pure=False)
