"""How the workbook is run, apart from what it computes.

* :mod:`~regen_suspension.workflow.batch`: every chapter notebook executed and exported (``make run``),
  its parameters validated, its figures and tables published; also ``make strip``;
* :mod:`~regen_suspension.workflow.papermill_sweep`: a chapter notebook over a grid of parameters,
  one process per case (``make sweep SPEC=...``), run by
  :mod:`~regen_suspension.workflow.papermill_case`;
* :mod:`~regen_suspension.workflow.dask_workers`: :func:`~regen_suspension.sweeps.grid_sweep` on a
  Dask cluster (:func:`~regen_suspension.workflow.dask_workers.dask_executor`);
* :mod:`~regen_suspension.workflow.bench`: the benchmark (``make bench``).

The physics (parameters, laws, circuit, model, vehicles, roads, simulation, metrics, sweeps,
studies, plotting, widgets) is the package above; nothing there imports this subpackage.
"""
