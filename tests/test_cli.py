"""The command line a control engineer uses (issue 13): --set, scenarios, output folders, errors, help."""
import argparse
import json
import zipfile

import numpy as np
import pytest

import plants
import scenarios.commands.cli as scli
from hyperstable.cli import _caused_by_interrupt, build_parser, error_message, main, plain_words
from scenarios.cosim.loop import ResultTable
from scenarios.cosim.master import MasterError
from scenarios.scenario.runner import controller_config
from scenarios.scenario.settings import apply_settings, parse_setting
from scenarios.scenario.spec import SCENARIO_DIR, find, load, names


@pytest.fixture
def in_tmp(tmp_path, monkeypatch):
    """Run in an empty folder (default output folders land there) with a private FMU cache."""
    monkeypatch.chdir(tmp_path)
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "cache"))
    monkeypatch.setenv("MPLBACKEND", "Agg")
    return tmp_path


def _one_line_error(capsys, argv, expect: str):
    """``argv`` exits 2 with one line ``hyperstable: error: ...`` containing ``expect``, no traceback."""
    try:
        rc = main(argv)
    except SystemExit as exc:      # argparse errors leave through Parser.error -> exit(2)
        rc = exc.code
    err = capsys.readouterr().err
    assert rc == 2, err
    lines = err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("hyperstable: error: "), err
    assert expect in lines[0] and "Traceback" not in err
    return lines[0]


# ------------------------------------------------------------------ --set
def test_parse_setting_reads_toml_values():
    assert parse_setting("eta=0.1") == (None, "eta", None, 0.1)
    assert parse_setting("controller.u_max[2]=8") == ("controller", "u_max", 2, 8)
    assert parse_setting("u_min=[0, 0]") == (None, "u_min", None, [0, 0])
    assert parse_setting("output=sigmoid") == (None, "output", None, "sigmoid")
    assert parse_setting("anti_windup=false")[3] is False
    with pytest.raises(ValueError, match="expected NAME=VALUE"):
        parse_setting("eta")
    with pytest.raises(ValueError, match="is not a parameter name"):
        parse_setting("1eta=2")


def test_apply_settings_sets_controller_and_plant_parameters():
    sc = find("switching")
    new, applied = apply_settings(sc, ["eta=0.05", "switch_at=2000", "u_max[2]=4", "plant.b1_1=0.4"])
    assert applied == {"controller.eta": 0.05, "plant.switch_at": 2000, "controller.u_max": [5.0, 4],
                       "plant.b1_1": 0.4}
    assert new.overrides["eta"] == 0.05 and new.plant_params == {"switch_at": 2000, "b1_1": 0.4}
    cfg = controller_config(new, "default", 0)
    assert cfg.eta == 0.05 and cfg.u_max == (5.0, 4.0)
    assert sc.overrides == {} and sc.plant_params == {}          # the original is untouched
    assert apply_settings(sc, []) == (sc, {})


@pytest.mark.parametrize("item, message", [
    ("eta=-1", "--set 'eta=-1': eta = -1.0 is out of range; allowed: [1e-12, 10] (0: off)"),
    ("nope=1", "unknown parameter 'nope'; allowed: controller settings y_lags"),
    ("plant.eta=1", "unknown parameter 'eta' of plant 'switching'; allowed: switch_at"),
    ("controller.switch_at=1", "unknown controller setting 'switch_at'"),
    ("switch_at=-5", "SwitchingParams.switch_at = -5 is out of range"),
    ("u_max[3]=1", "channel 3 out of range; allowed: 1 .. 2"),
    ("eta[1]=1", "[channel] is for per-channel controller settings only"),
    ("u_min=[0, 0, 0]", "needs one value per channel"),
    ("output=foo", "output = 'foo': allowed: bipolar, sigmoid, linear"),
])
def test_apply_settings_refuses_like_the_scenario_file(item, message):
    with pytest.raises(ValueError) as info:
        apply_settings(find("switching"), [item])
    assert message in str(info.value) and "\n" not in str(info.value)


def test_a_name_of_both_controller_and_plant_needs_a_prefix(monkeypatch):
    from dataclasses import dataclass, field

    @dataclass(frozen=True)
    class Params:
        eta: float = field(default=1.0, metadata={"low": 0.0})

    fake = type("Fake", (plants.Plant,), {"Params": Params, "n_u": 2, "n_y": 2})
    monkeypatch.setitem(plants.REGISTRY, "switching", fake)
    with pytest.raises(ValueError, match="write controller.eta or plant.eta"):
        apply_settings(_with_plant(find("paper"), "switching"), ["eta=0.1"])
    new, applied = apply_settings(_with_plant(find("paper"), "switching"), ["plant.eta=0.5"])
    assert applied == {"plant.eta": 0.5} and new.plant_params == {"eta": 0.5}


def _with_plant(sc, name):
    from dataclasses import replace
    return replace(sc, plant=name, plant_params={})


def test_set_on_simulate_changes_the_run_and_is_recorded(in_tmp, capsys):
    argv = ["simulate", "switching", "--samples", "300", "--backend", "inprocess", "--out", "a"]
    assert main(argv) == 0
    assert main(argv[:-1] + ["b", "--set", "switch_at=100", "--set", "u_max=0.5", "--set", "u_min=-0.5"]) == 0
    a, b = ResultTable.from_csv(in_tmp / "a" / "result.csv"), ResultTable.from_csv(in_tmp / "b" / "result.csv")
    assert np.max(np.abs(b.channels("u"))) <= 0.5 < np.max(np.abs(a.channels("u")))
    m = json.loads((in_tmp / "b" / "metrics.json").read_text())
    assert m["settings"] == {"plant.switch_at": 100, "controller.u_max": 0.5, "controller.u_min": -0.5}
    assert m["u_max"] == [0.5, 0.5] and m["u_min"] == [-0.5, -0.5]
    assert "set: plant.switch_at = 100" in capsys.readouterr().out


def test_set_with_a_bad_value_is_one_line(in_tmp, capsys):
    _one_line_error(capsys, ["simulate", "--set", "forgetting=2"], "--set 'forgetting=2': forgetting = 2.0")
    _one_line_error(capsys, ["compare", "--set", "u_min=9"], "u_min[1] = 9.0 must be below u_max[1]")
    assert not (in_tmp / "out").exists()


# ------------------------------------------------------- counts, scenarios
@pytest.mark.parametrize("argv, expect", [
    (["compare", "--seeds", "0"], "compare: argument --seeds: 0 is too small; allowed: a whole number >= 1"),
    (["compare", "--seeds", "-3"], "argument --seeds: -3 is too small"),
    (["simulate", "--samples", "0"], "argument --samples: 0 is too small; allowed: a whole number >= 2"),
    (["simulate", "--samples", "x"], "argument --samples: 'x' is not a whole number"),
    (["simulate", "--seed", "-1"], "argument --seed: -1 is too small; allowed: a whole number >= 0"),
    (["loop", "--seeds", "0"], "argument --seeds: 0 is too small"),
    (["loop", "--samples", "1"], "argument --samples: 1 is too small"),
    (["compare", "--span", "5:2"], "argument --span: '5:2': allowed: 0 <= FIRST < END"),
    (["simulate", "--format", "jpg"], "argument --format: invalid choice: 'jpg'"),
])
def test_counts_and_choices_are_refused_in_one_line(capsys, argv, expect):
    _one_line_error(capsys, argv, expect)


def test_span_where_nothing_uses_it_is_refused(capsys, in_tmp):
    _one_line_error(capsys, ["compare", "--all", "--span", "0:100"], "--span does not combine with --all")
    assert main(["simulate", "--samples", "200", "--backend", "inprocess", "--out", "run"]) == 0
    capsys.readouterr()
    _one_line_error(capsys, ["plot", "run", "--span", "0:100"], "--span applies to compare folders; run is a "
                                                               "simulate folder")


def test_scenarios_lists_every_scenario_with_a_description(capsys, in_tmp):
    (in_tmp / "paper").mkdir()               # a folder named like a scenario does not confuse the list
    assert main(["scenarios"]) == 0
    out = capsys.readouterr().out.splitlines()
    for name in names():
        sc = load(SCENARIO_DIR / f"{name}.toml")
        line = next(row for row in out if row.startswith(name + " "))
        assert sc.description[:30] in line and sc.plant in line


# ------------------------------------------------------------ output folders
def test_output_folders_are_named_by_scenario_and_controller(in_tmp, capsys):
    assert scli.output_folder("paper", "default").as_posix() == "out/paper"
    assert scli.output_folder("paper", "paper").as_posix() == "out/paper-paper"
    assert main(["simulate", "--controller", "pi", "--samples", "200", "--backend", "inprocess"]) == 0
    assert (in_tmp / "out" / "paper-pi" / "result.csv").is_file() and not (in_tmp / "out" / "paper").exists()
    assert main(["simulate", "--samples", "200", "--backend", "inprocess", "--format", "svg"]) == 0
    written = sorted(p.name for p in (in_tmp / "out" / "paper").iterdir() if not p.name.startswith("."))
    assert written == sorted(["result.csv", "metrics.json", "status.json"] + [f"{n}.svg" for n in
                             ("outputs", "error", "control", "estimates", "gains", "modelling_error")])


def test_samples_says_where_the_window_moved(in_tmp, capsys):
    assert main(["simulate", "--samples", "300", "--backend", "inprocess"]) == 0
    out = capsys.readouterr().out
    assert "note: --samples 300: the scenario's window [2500, 5000) of 5000 samples is scaled to [150, 300)" in out
    m = json.loads((in_tmp / "out" / "paper" / "metrics.json").read_text())
    assert m["window"] == [150, 300] and m["window_moved"]["scenario_window"] == [2500, 5000]
    assert m["window_moved"]["window"] == [150, 300]
    ch = m["channels"][0]
    for key in ("rms_u", "share_at_limits", "share_at_limits_run", "longest_at_limits_run",
                "overshoot_pct_median", "settling_samples_worst", "max_abs_error_bedding_in"):
        assert key in ch
    assert m["u_min"] == [-5.0, -5.0] and m["description"] == find("paper").description
    assert main(["simulate", "--backend", "inprocess", "--samples", "5000", "--out", "full"]) == 0
    assert json.loads((in_tmp / "full" / "metrics.json").read_text())["window_moved"] is None


def test_compare_writes_the_bar_chart_and_the_small_multiples(in_tmp, capsys):
    assert main(["compare", "--samples", "200", "--backend", "inprocess", "--span", "100:160"]) == 0
    folder = in_tmp / "out" / "compare-paper"
    data = json.loads((folder / "compare.json").read_text())
    assert set(data["ratio_to_floor"]) == {"default", "paper", "no-network", "pi"} and data["window"] == [100, 200]
    assert (folder / "compare_ratio.png").is_file() and (folder / "compare_outputs.png").is_file()
    # plot redraws from the files alone
    (folder / "compare_ratio.png").unlink()
    assert main(["plot", str(folder), "--format", "pdf"]) == 0
    assert (folder / "compare_ratio.pdf").is_file() and (folder / "compare_outputs.pdf").is_file()


def test_plot_redraws_a_simulate_folder_and_refuses_other_folders(in_tmp, capsys):
    assert main(["simulate", "--samples", "200", "--backend", "inprocess"]) == 0
    folder = in_tmp / "out" / "paper"
    for f in folder.glob("*.png"):
        f.unlink()
    assert main(["plot", str(folder)]) == 0
    assert (folder / "outputs.png").is_file() and (folder / "modelling_error.png").is_file()
    _one_line_error(capsys, ["plot", str(in_tmp)], "holds neither result.csv")


# ------------------------------------------------------------ the actuator
def test_quadruple_tank_controller_limits_match_its_pumps():
    sc = find("quadruple_tank")
    pumps = plants.get("quadruple_tank").Params()
    for variant in ("default", "paper", "no-network"):
        cfg = controller_config(sc, variant, 0)
        assert cfg.u_min == (0.0, 0.0) and cfg.u_max == (pumps.v_max, pumps.v_max), variant


# ------------------------------------------------------------ references
def test_references_refuses_to_write_inside_an_installed_package(tmp_path, monkeypatch, capsys):
    site = tmp_path / "lib" / "python3.11" / "site-packages" / "scenarios"
    site.mkdir(parents=True)
    (site.parent / "pyproject.toml").write_text("")
    checkout = tmp_path / "src" / "scenarios"
    checkout.mkdir(parents=True)
    (checkout.parent / "pyproject.toml").write_text("")
    assert not scli.source_checkout(site) and scli.source_checkout(checkout)
    assert not scli.source_checkout(tmp_path / "nothing" / "scenarios")
    monkeypatch.setattr(scli, "SCENARIO_DIR", site)
    line = _one_line_error(capsys, ["references"], "belongs to an installed package, not a source checkout")
    assert "references --check" in line
    assert list(site.iterdir()) == []


# ------------------------------------------------------------ errors, help
def test_a_non_zip_fmu_is_one_line(tmp_path, capsys):
    bad = tmp_path / "bad.fmu"
    bad.write_text("not a zip")
    # validate reports it as that file's problem (and goes on with the other files): exit 1, no traceback
    assert main(["validate", str(bad)]) == 1
    out = capsys.readouterr()
    assert f"{bad}: 1 problem(s)" in out.out and "not an FMU (an FMU is a zip archive)" in out.out
    assert "Traceback" not in out.out + out.err


def test_an_output_folder_that_cannot_be_made_names_the_path(in_tmp, capsys):
    (in_tmp / "file").write_text("")
    line = _one_line_error(capsys, ["simulate", "--samples", "100", "--backend", "inprocess", "--out",
                                    str(in_tmp / "file" / "sub")], "not a directory")
    assert str(in_tmp / "file") in line


def test_error_messages_of_every_kind_are_one_line():
    perm = error_message(PermissionError(13, "Permission denied", "/ro/out"))
    assert perm.startswith("permission denied: /ro/out") and "--out" in perm and "XDG_CACHE_HOME" in perm
    assert error_message(PermissionError(13, "Permission denied")).startswith("permission denied (")
    assert error_message(zipfile.BadZipFile("File is not a zip file")).startswith("not an FMU")
    assert error_message(MasterError("plant: fmi2DoStep at t = 3: fmi2Discard")) == \
        "plant: fmi2DoStep at t = 3: fmi2Discard"
    odd = error_message(RuntimeError("boom\n  second line"))
    assert odd.startswith("RuntimeError: boom second line") and "HYPERSTABLE_TRACEBACK" in odd


def test_an_unexpected_exception_is_one_line_and_exit_2(monkeypatch, capsys):
    def boom(args):
        raise RuntimeError("the FMU layer broke")
    monkeypatch.setattr(scli, "_list", boom)
    _one_line_error(capsys, ["scenarios"], "RuntimeError: the FMU layer broke")


def _subparsers(parser):
    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction):
            for name, sub in action.choices.items():
                yield name, sub
                yield from ((f"{name} {n}", s) for n, s in _subparsers(sub))


def test_help_is_in_plain_words_and_every_option_has_one():
    parser = build_parser()
    assert plain_words("``x`` and :func:`y` and `z`_::\n") == "x and y and z:\n"
    mine = {"simulate", "compare", "plot", "scenarios", "references", "loop"}
    for name, sub in _subparsers(parser):
        text = sub.format_help()
        assert "``" not in text and ":func:" not in text and ":mod:" not in text, name
        if name in mine:
            for action in sub._actions:
                if not isinstance(action, argparse._HelpAction):
                    assert action.help, (name, action.dest)


def test_an_error_an_interrupt_caused_counts_as_the_interrupt():
    """What an extension module raises when a SIGINT lands in its initialisation (pybind11: an
    ImportError from the KeyboardInterrupt) is the interrupt, directly or further down the chain;
    other errors are not, and a chain that loops ends."""
    def raised(make):
        try:
            make()
        except Exception as exc:  # noqa: BLE001
            return exc

    def pybind():
        try:
            raise KeyboardInterrupt
        except KeyboardInterrupt as k:
            raise ImportError("initialization failed") from k

    def deeper():
        try:
            pybind()
        except ImportError:
            raise RuntimeError("while importing the figures")     # implicit context

    assert _caused_by_interrupt(raised(pybind)) and _caused_by_interrupt(raised(deeper))
    assert not _caused_by_interrupt(raised(lambda: int("x")))
    loop = ValueError("a")
    loop.__context__ = ValueError("b")
    loop.__context__.__context__ = loop
    assert not _caused_by_interrupt(loop)


def test_main_watches_sigint_only_where_python_handles_it_and_puts_the_handler_back(capsys):
    """main records an interrupt with a handler of its own (a library may turn the KeyboardInterrupt into
    another error without chaining it) and restores Python's handler after; a caller that ignores SIGINT
    keeps ignoring it."""
    import signal
    before = signal.getsignal(signal.SIGINT)
    try:
        assert before is signal.default_int_handler
        assert main(["scenarios"]) == 0
        assert signal.getsignal(signal.SIGINT) is signal.default_int_handler
        signal.signal(signal.SIGINT, signal.SIG_IGN)
        assert main(["scenarios"]) == 0
        assert signal.getsignal(signal.SIGINT) is signal.SIG_IGN
    finally:
        signal.signal(signal.SIGINT, before)
    capsys.readouterr()
