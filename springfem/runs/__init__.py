"""Running scenes at scale: sweeps on Dask, the results directory, ensembles, run guards.

- :mod:`~springfem.runs.sweep`: a scene run for every combination of parameter values;
- :mod:`~springfem.runs.executor`: a ``concurrent.futures`` executor on a Dask scheduler;
- :mod:`~springfem.runs.store`: results directories (manifest, one record per task);
- :mod:`~springfem.runs.ensemble`: one task function over many parameter sets, summaries
  with standard errors;
- :mod:`~springfem.runs.memory`: a scene's memory estimate, checked before it runs;
- :mod:`~springfem.runs.progress`: a progress line for long relaxations;
- :mod:`~springfem.runs.host`: the machine a measurement ran on.

The submodules are imported on use (the sweep's Dask is heavy).
"""
