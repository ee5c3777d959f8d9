"""``hyperstable export``: --set start values, errors without tracebacks, no silent overwrite."""
import zipfile
from xml.etree import ElementTree

import pytest

from hyperstable.cli import main


def _starts(path) -> dict:
    with zipfile.ZipFile(path) as z:
        root = ElementTree.fromstring(z.read("modelDescription.xml"))
    return {sv.get("name"): sv[0].get("start") for sv in root.find("ModelVariables")}


def test_set_gives_start_values_checked_like_the_toml(tmp_path, capsys):
    assert main(["export", "controller", "--out", str(tmp_path), "--set", "eta=0.1",
                 "--set", "lam1=[0.4, 0.5]", "--set", "anti_windup=false"]) == 0
    s = _starts(tmp_path / "HyperstableController.fmu")
    assert float(s["eta"]) == 0.1 and float(s["lam1[1]"]) == 0.4 and float(s["lam1[2]"]) == 0.5
    assert s["anti_windup"] == "false"
    assert main(["export", "plant", "paper", "--out", str(tmp_path), "--set", "b1=0.4"]) == 0
    assert float(_starts(tmp_path / "Plant_Paper.fmu")["b1"]) == 0.4


@pytest.mark.parametrize("argv, words", [
    (["export", "controller", "--set", "etaa=0.1"], ["etaa", "allowed", "eta"]),
    (["export", "controller", "--set", "eta=-1"], ["eta", "-1", "allowed"]),
    (["export", "controller", "--set", "lam1=[1, 2, 3]"], ["lam1", "length n = 2"]),
    (["export", "controller", "--set", "eta"], ["eta", "NAME=VALUE"]),
    (["export", "plant", "paper", "--set", "b9=1"], ["b9", "allowed", "b1"]),
])
def test_bad_assignments_are_one_line_errors_with_exit_2(tmp_path, capsys, argv, words):
    assert main(argv + ["--out", str(tmp_path)]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("hyperstable: error:") and "\n" not in err and "Traceback" not in err
    for w in words:
        assert w in err
    assert not list(tmp_path.iterdir())          # nothing written


def test_no_silent_overwrite_of_an_fmu_of_another_interface(tmp_path, capsys):
    out = ["--out", str(tmp_path)]
    assert main(["export", "controller", *out]) == 0
    target = tmp_path / "HyperstableController.fmu"
    before = target.read_bytes()
    assert main(["export", "controller", "--channels", "3", *out]) == 2
    assert "another interface" in capsys.readouterr().err
    assert target.read_bytes() == before                  # untouched
    assert main(["export", "controller", "--set", "eta=0.2", *out]) == 0   # same interface: replaced
    assert float(_starts(target)["eta"]) == 0.2
    assert main(["export", "controller", "--channels", "3", "--force", *out]) == 0
    assert "r[3]" in _starts(target)
    (tmp_path / "Plant_Paper.fmu").write_text("not a zip")
    assert main(["export", "plant", "paper", *out]) == 2
    assert "not an FMU" in capsys.readouterr().err
