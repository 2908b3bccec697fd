# Conda users: `conda env create -f environment/environment.yml`, then `pip install -e lib`.
# Same packages and versions as environment/requirements.txt.
name: regen-suspension
channels:
  - conda-forge
dependencies:
  - python=3.11
  - numpy=2.4.6
  - scipy=1.17.1
  - pandas=3.1.2
  - matplotlib=3.11.2
  - numba=0.68.1
  - llvmlite=0.50.0
  - jupyterlab=4.6.7
  - ipywidgets=8.1.9
  - ipykernel=7.4.0
  - nbconvert=7.18.0
  - papermill=2.7.0
  - nbval=0.11.0
  - jsonschema=4.24.1  # see requirements.txt
  - pytest=9.2.0
  - pyyaml=6.0.4
  - dask=2026.11.0
  - distributed=2026.11.0
