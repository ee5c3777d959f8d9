"""The FMI 3.0 controller in the master's closed loop (needs the master's FMI 3.0 support):
with the paper plant as an FMI 2.0 or FMI 3.0 FMU, Gauss-Seidel and Jacobi, every u and y
equal to the FMI 2.0 controller's loop to 1e-12 (measured: bit for bit)."""
import numpy as np
import pytest

from controller_fmu.export import export_controller, export_plant
from scenarios.cosim.master import Connection, FMUSpec, Master

N, STEPS = 2, 600


@pytest.fixture(scope="module")
def fmus(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("fmi3_master")
    return {("c", 2): export_controller(tmp, N, name="C2"), ("c", 3): export_controller(tmp, N, name="C3", fmi=3),
            ("p", 2): export_plant("paper", tmp, name="P2"), ("p", 3): export_plant("paper", tmp, name="P3", fmi=3)}


def _loop(fmus, controller, plant, mode):
    rng = np.random.default_rng(7)
    R = np.repeat(rng.uniform(-1, 1, (STEPS // 100, N)), 100, axis=0)
    params = {"input_delay": 2} if mode == "jacobi" else {}
    specs = [FMUSpec("controller", fmus[("c", controller)], params), FMUSpec("plant", fmus[("p", plant)])]
    wires = [Connection("controller", f"u[{i + 1}]", "plant", f"u[{i + 1}]") for i in range(N)] + \
            [Connection("plant", f"y[{i + 1}]", "controller", f"y[{i + 1}]") for i in range(N)]
    res = Master(specs, wires, 1.0, mode).run(STEPS, inputs={("controller", f"r[{i + 1}]"): R[:, i]
                                                              for i in range(N)}, record="controller")
    return np.column_stack([res[f"{k}[{i + 1}]"] for k in ("u", "y") for i in range(N)])


@pytest.mark.parametrize("mode", ["gauss-seidel", "jacobi"])
@pytest.mark.parametrize("controller, plant", [(3, 2), (3, 3), (2, 3)])
def test_fmi3_closed_loop_equals_fmi2(fmus, mode, controller, plant):
    base = _loop(fmus, 2, 2, mode)
    assert np.abs(base[:, :N]).std() > 0.1                    # the loop did move
    np.testing.assert_allclose(_loop(fmus, controller, plant, mode), base, rtol=0, atol=1e-12)
