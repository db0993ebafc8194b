"""The one store of flights: ``decm-mj demo``, ``paper``, ``sweep`` and ``explore`` fly
through its driver (:func:`~decm_mj.experiments.store.driver.fly_store`).

A store is a folder ``DIR`` holding

* ``runs/<address[:16]>/``: one folder per flight, named by its content address
  (:mod:`~decm_mj.experiments.store.address`), with ``summary.json``, ``rollout.npz`` and
  ``recording.rrd`` when kept (:mod:`~decm_mj.experiments.store.record_modes`) and
  ``row.json`` written last (:mod:`~decm_mj.experiments.store.folders`);
* ``results.parquet`` and ``results.csv``: one row per flight of the last invocation
  (:mod:`~decm_mj.experiments.store.table`);
* for named flights (the demo's tasks, the paper's experiments, the exploration tasks):
  ``names.json`` and ``by-name/<name>`` (:mod:`~decm_mj.experiments.store.names`).

Every file is written atomically (:func:`decm_mj.fileio.atomic_write`). The one resume rule
(:mod:`~decm_mj.experiments.store.resume`): a flight is finished when its ``row.json``
exists and it kept the files this invocation asks for. Because the address includes the
hash of the flight code, a code change flies every flight again (the old folders stay until
deleted); plans are cached by their own key and reused
(:mod:`~decm_mj.experiments.store.plans`). Where the flights run:
:mod:`~decm_mj.experiments.store.executors`; what a worker does:
:mod:`~decm_mj.experiments.store.worker`.
"""
