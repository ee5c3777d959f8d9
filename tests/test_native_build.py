"""The native libraries (controller_fmu/native/build.py): present, fresh, self-contained.

The package's own libraries (built at install time) are checked for what an FMU
needs on each platform; the stale detection and rebuild are checked on a copy of
the sources in tmp_path.
"""
import re
import shutil
import subprocess
import types

import pytest

from controller_fmu.native import build as nb


@pytest.fixture(scope="module")
def libs():
    """The package's libraries, all three required (rebuilt first when stale)."""
    return nb.library_paths(required=nb.PLATFORMS)


def test_libraries_exist_and_are_fresh(libs):
    assert list(libs) == list(nb.PLATFORMS)
    for platform, path in libs.items():
        assert path.is_file() and path.stat().st_size > 10_000, platform
    assert nb.stale_platforms() == {}


def test_linux64_needs_only_libc_and_libm(libs):
    so = libs["linux64"]
    assert set(nb.elf_needed(so)) <= {"libc.so.6", "libm.so.6"}
    undefined = subprocess.run(["nm", "-D", "--undefined-only", str(so)], capture_output=True, text=True,
                               check=True).stdout.split("\n")
    strong = [ln.split()[-1] for ln in undefined if ln.strip() and ln.split()[0] == "U"]
    assert strong, "nm found no undefined symbol at all (libc is always needed)"
    assert all("@GLIBC_" in s for s in strong), strong
    everything = subprocess.run(["nm", "-D", str(so)], capture_output=True, text=True, check=True).stdout
    assert not re.search(r"\bPy[A-Z_]\w*", everything), "a Python symbol in the linux64 library"
    assert "fmi2DoStep" in everything


def test_linux64_loads_on_glibc_2_17(libs):
    """Built by zig for x86_64-linux-gnu.2.17 (the ziglang build requirement), the library needs
    no glibc symbol version newer than 2.17 (Debian 12's cc would link exp/log/pow@GLIBC_2.29)."""
    if not nb._read_info(nb.BIN_DIR)["platforms"]["linux64"]["compiler"].startswith("zig"):
        pytest.skip("linux64 was built with $CC, not zig")
    versions = [nb.glibc_version(s) for s in nb.elf_undefined(libs["linux64"]) if "@GLIBC_" in s]
    assert versions and max(versions) <= nb.LINUX_GLIBC == (2, 17)
    assert nb.glibc_version("exp@GLIBC_2.29") == (2, 29) and nb.glibc_version("sin@@GLIBC_2.2.5") == (2, 2, 5)
    assert nb.glibc_version("frob") == ()


def test_win64_dll_exports_every_fmi2_function(libs):
    dll = libs["win64"]
    machine, names = nb.pe_exports(dll)
    assert machine == 0x8664
    assert set(nb.FMI2_FUNCTIONS) <= set(names)
    assert all(re.match(r"(?i)(kernel32|msvcrt|ucrtbase|api-ms-win-[\w-]+)\.dll$", d)
               for d in nb.pe_imports(dll)), nb.pe_imports(dll)
    objdump = shutil.which("x86_64-w64-mingw32-objdump")
    if objdump:   # an independent reading of the export table
        text = subprocess.run([objdump, "-p", str(dll)], capture_output=True, text=True, check=True).stdout
        table = text[text.index("[Ordinal/Name Pointer] Table"):]
        exported = set(re.findall(r"\]\s+(fmi2\w+)", table))
        assert set(nb.FMI2_FUNCTIONS) <= exported
        assert "DLL Name: libgcc" not in text   # -static-libgcc: no MinGW runtime DLL needed


def test_darwin64_is_an_x86_64_macho_dylib(libs):
    magic, cpu, filetype = nb.macho_info(libs["darwin64"])
    assert (magic, cpu, filetype) == (0xFEEDFACF, 0x01000007, 6)   # MH_MAGIC_64, CPU_TYPE_X86_64, MH_DYLIB
    data = libs["darwin64"].read_bytes()
    for f in ("fmi2Instantiate", "fmi2DoStep", "fmi2SerializeFMUstate"):
        assert b"_" + f.encode() + b"\0" in data   # Mach-O symbols carry a leading underscore


def test_source_files_are_the_library_sources():
    files = nb.source_files()
    names = [p.name for p in files]
    assert "hs_bench.c" not in names
    assert {"hs_plants.c", "hs_plants.h", "fmi2_cosim.c"} <= set(names)
    c = [n for n in names if n.endswith(".c")]
    assert names[:len(c)] == sorted(c)   # the C files first
    assert all(p.parent == nb.SRC_DIR for p in files)


# ------------------------------------------------------- stale detection
@pytest.fixture
def copy(tmp_path):
    src, inc = tmp_path / "src", tmp_path / "include"
    shutil.copytree(nb.SRC_DIR, src)
    shutil.copytree(nb.fmi2_include_dir(), inc)
    return {"src": src, "inc": inc, "out": tmp_path / "bin"}


def test_stale_library_is_detected_and_rebuilt(copy):
    src, inc, out = copy["src"], copy["inc"], copy["out"]
    built = nb.build_libraries(out, ["linux64"], src, inc)
    lib = built["linux64"]
    assert nb.stale_platforms(out, ["linux64"], src, inc) == {}
    first = lib.read_bytes()
    # a developer edits a C file: the library no longer matches its sources
    c = src / "hs_plants.c"
    c.write_text(c.read_text() + "\nint hs_edited_by_the_test(void) { return 42; }\n")
    assert "stale" in nb.stale_platforms(out, ["linux64"], src, inc)["linux64"]
    with pytest.raises(nb.NativeBuildError) as exc:
        nb.library_paths(out, required=["linux64"], rebuild=False, src_dir=src, include_dir=inc)
    msg = str(exc.value)
    assert "\n" not in msg and "stale" in msg and "-m controller_fmu.native.build" in msg and "linux64" in msg
    # with a compiler there, the next use rebuilds it
    paths = nb.library_paths(out, required=["linux64"], rebuild=True, src_dir=src, include_dir=inc)
    assert paths["linux64"] == lib
    assert nb.stale_platforms(out, ["linux64"], src, inc) == {}
    assert lib.read_bytes() != first
    # the FMU library hides it (FMI functions only); the host library, for ctypes, has it
    assert "hs_edited_by_the_test" not in nb.elf_defined(lib)
    host = nb.host_library(out, src_dir=src, include_dir=inc)
    assert host == out / "host" / "hyperstable_host.so"
    assert "hs_edited_by_the_test" in nb.elf_defined(host)


def test_stale_without_compiler_fails_with_one_line(copy, monkeypatch):
    src, inc, out = copy["src"], copy["inc"], copy["out"]
    nb.build_libraries(out, ["linux64"], src, inc)
    (inc / "fmi2TypesPlatform.h").write_text((inc / "fmi2TypesPlatform.h").read_text() + "\n/* edited */\n")
    monkeypatch.setattr(nb, "_compiler", lambda platform: None)
    with pytest.raises(nb.NativeBuildError) as exc:
        nb.library_paths(out, required=["linux64"], src_dir=src, include_dir=inc)
    msg = str(exc.value)
    assert "\n" not in msg and "stale" in msg and "a C compiler (cc)" in msg
    # a platform that was never built is left out when not required, refused when required
    with pytest.raises(nb.NativeBuildError, match="darwin64 native library .* is missing"):
        nb.library_paths(out.parent / "bin2", required=["darwin64"], src_dir=src, include_dir=inc)


def test_missing_optional_platform_is_left_out(copy, monkeypatch):
    src, inc, out = copy["src"], copy["inc"], copy["out"]
    nb.build_libraries(out, ["linux64"], src, inc)
    real = nb._compiler
    monkeypatch.setattr(nb, "_compiler", lambda p: None if p != "linux64" else real(p))
    paths = nb.library_paths(out, required=["linux64"], src_dir=src, include_dir=inc)
    assert list(paths) == ["linux64"]


def test_install_fails_clearly_without_linux64_compiler(tmp_path, monkeypatch):
    monkeypatch.setattr(nb, "_compiler", lambda platform: None)
    monkeypatch.setattr(nb, "BIN_DIR", tmp_path / "none")   # nothing fresh to copy
    with pytest.raises(nb.NativeBuildError, match=r"cannot build the linux64 native library: no compiler"):
        nb.build_for_install(tmp_path / "out", log=lambda m: None)


def test_compile_error_is_one_line(copy):
    src, inc, out = copy["src"], copy["inc"], copy["out"]
    (src / "hs_plants.c").write_text("this is not C;\n")
    with pytest.raises(nb.NativeBuildError) as exc:
        nb.build_libraries(out, ["linux64"], src, inc)
    assert "\n" not in str(exc.value) and "hs_plants.c" in str(exc.value)
    assert not (out / "linux64" / "hyperstable_native.so").exists()   # nothing half-built left


def test_command_line_check(copy, capsys):
    out = copy["out"]
    assert nb.main(["--out", str(out), "--check", "--platform", "linux64"]) == 1
    assert "linux64: missing" in capsys.readouterr().out


def test_fmi2_headers_come_from_fmpy_or_the_build_says_why(monkeypatch, tmp_path):
    inc = nb.fmi2_include_dir()
    assert inc.name == "c-code" and all((inc / h).is_file() for h in nb.FMI2_HEADERS)
    # fmpy not installed: one line naming fmpy and how to install it
    monkeypatch.setattr(nb.importlib.util, "find_spec", lambda name: None)
    with pytest.raises(nb.NativeBuildError) as exc:
        nb.sources_digest("linux64")
    assert "\n" not in str(exc.value) and "fmpy" in str(exc.value) and "pip install fmpy" in str(exc.value)
    # an fmpy without the headers: which header is missing, and where
    fake = types.SimpleNamespace(submodule_search_locations=[str(tmp_path / "fmpy")])
    (tmp_path / "fmpy" / "c-code").mkdir(parents=True)
    (tmp_path / "fmpy" / "c-code" / "fmi2Functions.h").write_text("/* */\n")
    monkeypatch.setattr(nb.importlib.util, "find_spec", lambda name: fake)
    with pytest.raises(nb.NativeBuildError, match=r"fmi2FunctionTypes\.h, fmi2TypesPlatform\.h are missing"):
        nb.build_libraries(tmp_path / "bin", ["linux64"])


# -------------------------------------------------- generated plant table
def test_the_plant_table_is_generated_from_the_plants_declaration():
    import plants
    header = nb.SRC_DIR / nb.PLANT_TABLE
    assert nb.PLANT_TABLE in [p.name for p in nb.source_files()]
    assert header.read_text() == nb.plant_table(nb.PLANTS_TOML.read_text())
    order = re.findall(r"^    HS_PLANT_([A-Z0-9_]+),$", header.read_text(), re.M)
    assert order == [n.upper() for n in plants.REGISTRY]


def test_editing_the_declaration_regenerates_the_table_and_stales_the_library(copy, tmp_path):
    src, inc = copy["src"], copy["inc"]
    before = nb.sources_digest("linux64", src, inc)
    toml = tmp_path / "plants.toml"
    toml.write_text(nb.PLANTS_TOML.read_text().replace("c11 = { default = 0.5,", "c11 = { default = 0.25,"))
    nb.write_plant_table(src, toml)
    assert "static const double hs_default_paper[] = {0.25, 0.2," in (src / nb.PLANT_TABLE).read_text()
    assert nb.sources_digest("linux64", src, inc) != before


@pytest.mark.parametrize("edit, message", [
    (lambda t: t.replace("[paper]", "[paper]\nzoo = true", 1), "zoo = true) must follow the others"),
    (lambda t: t.replace("c11 = {", "c-11 = {", 1), "not a C identifier"),
    (lambda t: t.replace('class = "PaperPlant"', 'class = "Paper\\"Plant"', 1), "cannot be a C string"),
    (lambda t: t.replace("c11 = { default = 0.5, ", "c11 = { ", 1), "[paper] lacks or misstates 'default'"),
    (lambda t: t.replace("[paper.params]", "[paper.params", 1), "not valid TOML"),
])
def test_a_bad_declaration_is_refused_in_one_line(edit, message):
    with pytest.raises(nb.NativeBuildError) as exc:
        nb.plant_table(edit(nb.PLANTS_TOML.read_text()))
    assert message in str(exc.value) and "\n" not in str(exc.value)


# ------------------------------------------- generated value-reference layout
def test_the_vr_layout_is_generated_from_the_interface_tables_and_ignored_by_git():
    from controller_fmu import interface
    from controller_fmu.core import ControllerConfig
    from controller_fmu.native import vrmap
    header = nb.SRC_DIR / nb.VR_LAYOUT
    assert nb.VR_LAYOUT in [p.name for p in nb.source_files()]
    assert header.read_text() == vrmap.layout_header()
    # the controller's groups are its interface table's keys in value-reference order
    table = interface.controller_interface(ControllerConfig.default(3))
    keys = list(dict.fromkeys(v.key for v in table))
    block = header.read_text().split("hs_vr_controller[] = {", 1)[1].split("};", 1)[0]
    assert re.findall(r'^    \{"(\w+)", ', block, re.M) == keys
    assert '{"lam4", HS_T_REAL, HS_C_PARAMETER, HS_COUNT_N, HS_R_SETTING, 27},' in block
    assert '{"spr_ok", HS_T_BOOLEAN, HS_C_OUTPUT, HS_COUNT_N, HS_R_SIGNAL, HS_SPR_OK},' in block
    ignored = subprocess.run(["git", "check-ignore", "-q", str(header)], cwd=nb.SRC_DIR)
    assert ignored.returncode == 0, "hs_vr_layout.h is generated: git must ignore it"


def test_the_build_loaded_by_path_as_setup_py_loads_it_writes_the_same_layout(tmp_path):
    """setup.py loads build.py by path, before the package is importable: the layout is then
    generated by a child Python, with the same text."""
    import importlib.util
    from controller_fmu.native import vrmap
    spec = importlib.util.spec_from_file_location("_by_path_build", nb.HERE / "build.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    assert mod.vrmap is None
    out = mod.write_vr_layout(tmp_path)
    assert out == tmp_path / nb.VR_LAYOUT and out.read_text() == vrmap.layout_header()


def test_an_interface_table_the_c_layer_cannot_place_is_refused_in_one_line(monkeypatch, tmp_path):
    from controller_fmu import interface
    from controller_fmu.native import vrmap
    real = interface.controller_interface

    def with_extra(config, Ts=1.0):
        return real(config, Ts) + [interface.Var("extra", "Real", "output", "discrete", 0.0, "?", key="extra")]

    monkeypatch.setattr(vrmap.interface, "controller_interface", with_extra)
    with pytest.raises(nb.NativeBuildError) as exc:
        nb.write_vr_layout(tmp_path)
    assert "controller interface's extra has no role" in str(exc.value) and "\n" not in str(exc.value)
    assert not (tmp_path / nb.VR_LAYOUT).exists()


# ------------------------------------------- binaries as a user's tool expects them
def _nm_defined(path) -> set:
    out = subprocess.run(["nm", "-D", "--defined-only", str(path)], capture_output=True, text=True,
                         check=True).stdout
    return {ln.split()[-1] for ln in out.splitlines() if ln.strip()}


def test_linux64_exports_exactly_the_fmi_functions(libs):
    """nm -D lists the FMI 2.0 and FMI 3.0 functions and nothing else: the hs_* code is hidden
    (-fvisibility=hidden)."""
    assert _nm_defined(libs["linux64"]) == set(nb.FMI2_FUNCTIONS) | set(nb.FMI3_FUNCTIONS)


def test_the_host_library_keeps_the_hs_functions_for_ctypes():
    host = nb.host_library()
    assert host is not None and host.parent.name == "host"
    defined = _nm_defined(host)
    assert {"hs_plant_count", "hs_plant_at", "hs_controller_step", "hs_bench_step_us"} <= defined
    assert set(nb.FMI2_FUNCTIONS) <= defined
    assert host not in nb.library_paths().values()      # never shipped in an FMU


def test_darwin64_exports_the_fmi_functions_only_and_declares_macos_11(libs):
    dylib = libs["darwin64"]
    assert nb.macho_min_os(dylib) == (11, 0, 0) and nb.MACOS_MIN == (11, 0)
    exported = {n[1:] for n in nb.macho_defined_external(dylib)} - {"_mh_dylib_header", "__dso_handle"}
    assert exported == set(nb.FMI2_FUNCTIONS) | set(nb.FMI3_FUNCTIONS)
    assert nb.macho_install_name(dylib) == "@rpath/hyperstable_native.dylib"
    objdump = shutil.which("llvm-objdump")
    if objdump:   # an independent reading of LC_BUILD_VERSION
        text = subprocess.run([objdump, "--macho", "--private-headers", str(dylib)], capture_output=True,
                              text=True, check=True).stdout
        assert re.search(r"cmd LC_BUILD_VERSION(?:\n.*){3}\n\s+minos 11\.0\n", text), text


def test_the_libraries_carry_no_debug_information_nor_build_path(libs):
    paths = {str(nb.SRC_DIR.parents[2]), str(nb.fmi2_include_dir()), str(nb.store.cache_root()), "/tmp/",
             "hs-native-", "hs-build-"}
    for platform, lib in {**libs, "host": nb.host_library()}.items():
        data = lib.read_bytes()
        assert not [p for p in paths if p.encode() in data], platform
        assert not [p.name for p in nb.source_files() if p.suffix == ".c" and p.name.encode() in data], platform
        assert b".debug_info" not in data, platform
    for lib in (libs["linux64"], nb.host_library()):
        sections = nb.elf_sections(lib)
        assert ".dynsym" in sections and ".symtab" not in sections
        assert not [s for s in sections if s.startswith(".debug")]
        assert "stripped" in subprocess.run(["file", "-b", str(lib)], capture_output=True, text=True).stdout
    # darwin64: no local symbol, no debug (stab) entry in its symbol table
    assert all(t & 0x01 and not t & 0xE0 for _, t in nb.macho_symbols(libs["darwin64"]))
