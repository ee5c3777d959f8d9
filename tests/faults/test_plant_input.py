"""Item 9: a finite but huge plant input never leaves a plant stuck (the plain models)."""
from __future__ import annotations

import numpy as np
import pytest

import plants


@pytest.mark.parametrize("name", plants.names())
def test_huge_finite_input_is_refused_and_changes_nothing(name):
    plant = plants.create(name)
    twin = plants.create(name)
    rng = np.random.default_rng(4)
    for _ in range(5):
        u = rng.uniform(0.2, 1.0, plant.n_u)
        plant.step(u)
        twin.step(u)
    before = plant.get_state()
    for value in (1e300, -1e300, 2 * plant.input_max):
        u = np.full(plant.n_u, 0.5)
        u[-1] = value
        with pytest.raises(ValueError, match=rf"u\[{plant.n_u}\] = .* is out of range; allowed: \|u\| <= "):
            plant.step(u)
        assert plant.get_state() == before
    for _ in range(5):                                  # not stuck: it goes on like its twin
        u = rng.uniform(0.2, 1.0, plant.n_u)
        np.testing.assert_array_equal(plant.step(u), twin.step(u))
