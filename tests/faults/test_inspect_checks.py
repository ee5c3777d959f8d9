"""``hyperstable inspect`` and the load-time check of ``[plant] fmu`` refuse a damaged FMU in one line.

Each variant of ``faulty_plant.py`` (a binary that is text, truncated or lacks
``fmi2DoStep``, a GUID the library refuses, two parameters on one value
reference, an archive entry outside the folder) is refused by ``inspect`` (exit
2, one line naming the file and the fault) and by a scenario naming it; the
binary is loaded in a child process, so a crash there leaves the caller alive.
"""
from __future__ import annotations

import zipfile

import faulty_plant
import pytest

from hyperstable.cli import main
from scenarios.cosim.user_plant import check_fmu, read_interface
from scenarios.scenario.spec import ScenarioError, load

FAULTS = {
    "no_dostep": "binaries/linux64/Faulty.so lacks FMI 2.0 function(s) fmi2DoStep",
    "text": "binaries/linux64/Faulty.so is not a loadable library (invalid ELF header)",
    "truncated": "the FMU crashed while loading its library (signal 7, bus error)",
    "guid": ("fmi2Instantiate returned NULL when instantiated in a child process (the FMU's last message: "
             "'fmi2Instantiate: GUID does not match'); the binary holds the GUID "
             f"{faulty_plant.GUID}, modelDescription.xml says {{00000000-0000-4000-8000-000000000000}}: "
             "they must be equal"),
    "dup_vr": ("value reference 3 (Real) is shared by 'where', 'at', each with a start value; allowed: unique "
               "value references (aliases share one, with one start value)"),
    "zip_abs": ("zip entry '/tmp/hyperstable_zip_slip.txt' leaves the FMU's folder (an absolute path or '..'); "
                "allowed: relative paths inside the archive"),
    "zip_dotdot": ("zip entry 'resources/../../hyperstable_zip_slip.txt' leaves the FMU's folder (an absolute "
                   "path or '..'); allowed: relative paths inside the archive"),
}
SCENARIO = """name = "damaged"
Ts = 1.0
samples = 20

[plant]
fmu = "{fmu}"
inputs = ["u"]
outputs = ["y"]

[[reference]]
kind = "constant"
value = 1.0
"""


@pytest.mark.parametrize("variant", sorted(FAULTS))
def test_inspect_refuses_a_damaged_fmu_in_one_line(tmp_path, capsys, variant):
    fmu = faulty_plant.build(tmp_path, variant)
    assert main(["inspect", str(fmu)]) == 2
    captured = capsys.readouterr()
    assert captured.err.splitlines() == [f"hyperstable: error: fmu = {str(fmu)!r}: {FAULTS[variant]}"]
    assert captured.out == ""


@pytest.mark.parametrize("variant", sorted(FAULTS))
def test_a_scenario_naming_a_damaged_fmu_is_refused_at_load_time(tmp_path, variant):
    faulty_plant.build(tmp_path, variant, "Damaged.fmu")
    (tmp_path / "damaged.toml").write_text(SCENARIO.format(fmu="Damaged.fmu"))
    with pytest.raises(ScenarioError) as info:
        load(tmp_path / "damaged.toml")
    assert str(info.value) == f"{tmp_path / 'damaged.toml'}: plant.fmu = 'Damaged.fmu': {FAULTS[variant]}"


def test_the_undamaged_fmu_passes_every_check(tmp_path, capsys):
    fmu = faulty_plant.build(tmp_path, "ok")
    assert check_fmu(fmu).model_description.guid == faulty_plant.GUID
    assert main(["inspect", str(fmu)]) == 0
    assert "Faulty.fmu: FMI 2.0 co-simulation" in capsys.readouterr().out


def test_aliases_without_two_start_values_are_accepted_but_not_as_two_channels(tmp_path):
    """FMI 2.0 lets two outputs share a value reference (aliases); two channels cannot be one variable."""
    fmu = faulty_plant.build(tmp_path, "ok")
    alias = tmp_path / "Alias.fmu"
    extra = (b'    <ScalarVariable name="u2" valueReference="5" causality="input" variability="continuous">'
             b'<Real start="0.0"/></ScalarVariable>\n'
             b'    <ScalarVariable name="y2" valueReference="1" causality="output" variability="continuous" '
             b'initial="calculated"><Real/></ScalarVariable>\n')
    with zipfile.ZipFile(fmu) as src, zipfile.ZipFile(alias, "w") as dst:
        for item in src.infolist():
            data = src.read(item)
            if item.filename == "modelDescription.xml":
                data = data.replace(b"  </ModelVariables>", extra + b"  </ModelVariables>").replace(
                    b'<Outputs><Unknown index="2" dependencies=""/></Outputs>',
                    b'<Outputs><Unknown index="2" dependencies=""/><Unknown index="7" dependencies=""/></Outputs>'
                    b'<InitialUnknowns><Unknown index="7" dependencies=""/></InitialUnknowns>')
            dst.writestr(item, data)
    assert [v.name for v in read_interface(alias).outputs] == ["y", "y2"]      # legal aliases
    text = SCENARIO.format(fmu="Alias.fmu").replace('inputs = ["u"]', 'inputs = ["u", "u2"]')
    (tmp_path / "alias.toml").write_text(text.replace('outputs = ["y"]', 'outputs = ["y", "y2"]').replace(
        '[[reference]]\nkind = "constant"\nvalue = 1.0\n', '[[reference]]\nkind = "constant"\nvalue = 1.0\n\n' * 2))
    with pytest.raises(ScenarioError) as info:
        load(tmp_path / "alias.toml")
    assert str(info.value).endswith("plant.outputs = 'y2': 'y2' of Alias.fmu is an alias of 'y' (value reference 1); "
                                    "each channel needs a variable of its own")
