"""The paper plant, the plant registry and its declaration (plants/plants.toml)."""
import dataclasses
import pickle

import numpy as np
import pytest

import plants
from plants import PlantError


def test_paper_plant_by_hand():
    p = plants.create("paper")
    assert p.y.tolist() == [0.0, 0.0]
    y = p.step([1.0, 2.0])             # D = 1: y = b u
    assert y.tolist() == [0.5, 0.76]
    y = p.step([0.0, 0.0])             # D = 1 + 0.5*0.76 + 0 = 1.38
    D = 1 + 0.5 * 0.76
    assert y[0] == pytest.approx(0.5 * 0.25 / D + 0.2 * 0.0)
    assert y[1] == pytest.approx(0.27 * 0.76 ** 2 / D + 0.1 * 0.0)
    y2 = p.step([0.0, 0.0])
    D = 1 + y[0] * y[1] + 0.5 * 0.76
    assert y2[0] == pytest.approx(0.5 * y[0] ** 2 / D + 0.2 * 0.76)
    assert y2[1] == pytest.approx(0.27 * y[1] ** 2 / D + 0.1 * 0.5)


def test_paper_plant_raises_when_denominator_vanishes():
    p = plants.create("paper")
    state = p.get_state()
    state["yh"] = [[1.0, -1.0], [0.0, 0.0]]      # D = 1 + 1*(-1) + 0 = 0
    p.set_state(state)
    with pytest.raises(PlantError, match="denominator D = 0.0") as exc:
        p.step([0.0, 0.0])
    assert "sample 1" in str(exc.value) and "y(t-1) = [1.0, -1.0]" in str(exc.value)
    assert p.y.tolist() == [1.0, -1.0]           # nothing advanced


def test_registry():
    assert "paper" in plants.names()
    assert isinstance(plants.create("paper", b1=0.7), plants.PaperPlant)
    with pytest.raises(ValueError, match="unknown"):
        plants.create("nope")
    with pytest.raises(ValueError, match="unknown parameter"):
        plants.create("paper", bogus=1.0)
    with pytest.raises(ValueError, match="c11 = nan"):
        plants.create("paper", c11=float("nan"))


def test_plant_state_roundtrip():
    a = plants.create("paper")
    for u in ([0.3, 0.2], [0.1, 0.4]):
        a.step(u)
    b = plants.create("paper")
    b.set_state(a.get_state())
    np.testing.assert_array_equal(a.step([0.2, 0.2]), b.step([0.2, 0.2]))


def test_every_plant_is_its_plants_toml_entry():
    decl = plants.base.declarations()
    assert list(plants.REGISTRY) == list(decl)                       # one order: the TOML's
    assert list(plants.ZOO) == [n for n in decl if decl[n].get("zoo")]
    for name, cls in plants.REGISTRY.items():
        e = decl[name]
        assert (cls.__name__, cls.Params.__name__) == (e["class"], e["params_class"])
        assert (cls.n_u, cls.n_y, cls.discrete) == (e["n_u"], e["n_y"], e["discrete"])
        # the dataclass is bound in the plant's module under its declared name (pickle finds it)
        assert getattr(__import__(cls.__module__, fromlist=["_"]), e["params_class"]) is cls.Params
        fs = dataclasses.fields(cls.Params)
        assert [f.name for f in fs] == list(e["params"])
        for f in fs:
            spec = e["params"][f.name]
            assert f.default == spec["default"] and f.metadata["description"] == spec["text"]
            assert (f.metadata["low"], f.metadata["high"]) == (spec.get("low"), spec.get("high"))
        p = cls.Params()
        assert pickle.loads(pickle.dumps(p)) == p
        with pytest.raises(dataclasses.FrozenInstanceError):
            setattr(p, fs[0].name, 1.0)


def test_a_plant_class_must_match_its_entry():
    with pytest.raises(TypeError, match=r"plants.toml \[paper\] declares class 'PaperPlant', not 'Impostor'"):
        type("Impostor", (plants.Plant,), {}, table="paper")
    with pytest.raises(TypeError, match="unknown keyword"):
        type("PaperPlant", (plants.Plant,), {}, table="paper", n_u=3)   # the shape is the entry's
