"""The analysis layer of swarmsim: it reads results and calls the library; the simulator never
imports it (only ``swarmsim.cli`` does).

Modules:

* :mod:`analysis.metrics` — metrics of trajectories (spread, distance to consensus, fluctuation,
  settling and recovery steps, negative stock, mass balance) on tidy frames or level arrays;
* :mod:`analysis.stats` — ensemble means with 95% confidence intervals (re-levelled for
  multiple testing), SMD;
* :mod:`analysis.checks` — checks of Props. 4-9 as result objects (``swarmsim check``);
* :mod:`analysis.compare` — vehicle level vs aggregate model (``swarmsim compare``);
* :mod:`analysis.sweep` — where the aggregate model stops predicting a physical floor
  (``swarmsim compare`` in physical mode);
* :mod:`analysis.claims`, :mod:`analysis.paper`, :mod:`analysis.paper_report` — the paper's
  Section V with ensembles (``swarmsim paper``), and its report.md built from the results.
"""
