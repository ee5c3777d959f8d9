"""The Fmi2Slave of every hyperstable FMU (a thin adapter).

The export copies this script into the FMU's resources/ under a name unique to
the FMU kind (``hyperstable_controller_slave.py``, ...); the settings file beside
it says which runtime to build.  Registration and the sample logic live in
``controller_fmu.fmu.runtime`` / ``adapters``.
"""
from pythonfmu import Fmi2Slave

from controller_fmu.fmu.adapters import make_runtime


class HyperstableSlave(Fmi2Slave):
    author = "hyperstable"

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self.runtime = make_runtime(self)

    def setup_experiment(self, start_time, stop_time=None, tolerance=None):
        self.runtime.setup_experiment(start_time)

    def exit_initialization_mode(self):
        status = self.runtime.exit_initialization_mode()
        self.runtime.publish()
        return status

    def do_step(self, current_time, step_size):
        return self.runtime.step(current_time, step_size)

    def _get_fmu_state(self):
        return self.runtime.get_state()

    def _set_fmu_state(self, state):
        self.runtime.set_state(state)
        self.runtime.publish()
