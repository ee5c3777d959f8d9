"""Analysis: the figures of merit and the figures of a result table.

Above :mod:`scenarios.cosim` (it reads its result tables and writes through its atomic files).

- :mod:`~scenarios.analysis.metrics`: metrics per channel (errors, settling, overshoot, effort);
- :mod:`~scenarios.analysis.plots`: the figures of one run, drawn from its files alone;
- :mod:`~scenarios.analysis.plots_compare`: the figures of ``hyperstable compare``.
"""
