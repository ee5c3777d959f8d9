"""Studies: many runs of scenarios, and what they tell together.

Above :mod:`scenarios.scenario` (a study runs scenarios with its runner) and the rooms below it.
The study files stay in the package's own folders (``scenarios/sweeps/``, ``scenarios/zoo/``).

- :mod:`~scenarios.studies.pi_tuning`: the tuned-PI baseline, its gains found by a search on one seed;
- :mod:`~scenarios.studies.native_loop`: the search's closed loop on the compiled loop;
- :mod:`~scenarios.studies.zoo`: ``hyperstable zoo``, the plant zoo, the tuned PI beside the controller;
- :mod:`~scenarios.studies.sweep_spec`, :mod:`~scenarios.studies.sweep_exec`,
  :mod:`~scenarios.studies.sweep_results`, :mod:`~scenarios.studies.sweep`: ``hyperstable sweep``
  (a sweep file, its runs on Dask, their rows and summary, the command);
- :mod:`~scenarios.studies.bench`: ``hyperstable bench``, what a sample costs;
- :mod:`~scenarios.studies.longrun`: long runs (10^6 samples) of the paper and zoo scenarios, whether
  the gains and estimates settle, and what a setting costs (``docs/longrun-study.md``).
"""
