"""The Fmi2Slave of every hyperstable FMU of the python backend (a thin adapter).

The export writes a two-line slave script into the FMU's ``resources/`` under a
name unique to the FMU kind (``hyperstable_controller_slave.py``, ...) that
subclasses :class:`HyperstableSlaveBase` with the runtime of its kind (see
``controller_fmu.fmu.build.RUNTIMES``).  Registration and the sample logic live in
``controller_fmu.fmu.runtime`` and the ``runtime_*`` modules.
"""
from pythonfmu import Fmi2Slave


class HyperstableSlaveBase(Fmi2Slave):
    author = "hyperstable"
    #: the Runtime subclass of this FMU's kind
    runtime_class = None

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self.runtime = self.runtime_class(self)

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
