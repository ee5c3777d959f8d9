"""The co-simulation engine: FMUs stepped together, their rows recorded, run folders written.

The lowest room of :mod:`scenarios`; it imports no other room.

- :mod:`~scenarios.cosim.variables`: the variables of an FMI 2.0 or 3.0 model description as scalars;
- :mod:`~scenarios.cosim.slaves`: one method set for an FMI 2.0 or FMI 3.0 slave;
- :mod:`~scenarios.cosim.isolation`, :mod:`~scenarios.cosim.isolation_child`: a foreign FMU in a
  child process of its own;
- :mod:`~scenarios.cosim.plant_probe`, :mod:`~scenarios.cosim.user_plant`: a plant FMU the user
  brings, checked before it runs (and ``hyperstable inspect``);
- :mod:`~scenarios.cosim.master`: the master (Gauss-Seidel or Jacobi) over those slaves;
- :mod:`~scenarios.cosim.loop`: the in-process loop (Python controller and plant) and the result tables;
- :mod:`~scenarios.cosim.recorder`: the rows of a run, in memory or streamed to a CSV file;
- :mod:`~scenarios.cosim.files`: files written whole or not at all, and run folders.
"""
