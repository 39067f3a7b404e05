"""The runs layer: what every experiment and the pipeline share to run resumably.

- :mod:`enquery.runs.stages`: content-keyed stages with fsynced records (honest resume);
- :mod:`enquery.runs.cells`: an experiment's cells planned, run over a process pool or Ray,
  recorded as they finish, with the experiment's resolved ``config.json``;
- :mod:`enquery.runs.tasks`: the task runner (local pool or Ray, one torch thread per worker).

Claiming a run folder (refusing one that holds something else) is
:func:`enquery.checkpoints.folder.claim_run_folder`, which jobs below this layer use too.
"""
