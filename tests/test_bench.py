"""`hyperstable bench`: its output, the README block generated from its record, a fair floor.

No timing is asserted (speed is measured by the benchmark, never by tests).
"""
import json
import subprocess
import sys

import numpy as np

from scenarios.cosim.master import FMUSpec, Master
from scenarios.scenario.reference import paper_reference
from scenarios.studies import bench


def test_bench_quick_json_has_every_measurement():
    proc = subprocess.run([sys.executable, "-m", "hyperstable", "bench", "--quick", "--json"],
                          capture_output=True, text=True, timeout=900)
    assert proc.returncode == 0, proc.stderr
    res = json.loads(proc.stdout)
    keys = [key for key, _ in bench._ROWS]
    assert {"core_step_us", "native_step_us", "fmu_step_us", "native_fmu_step_us", "native_loop_us"} <= set(keys)
    for key in keys:
        assert set(res[key]) == {"median", "min", "max"} and res[key]["min"] > 0, key
    assert set(res["scaling"]) == {"1", "2", "4", "8", "16"}
    r = res["ratios"]
    assert r["core_to_native"] == res["core_step_us"]["median"] / res["native_step_us"]["median"]
    assert r["closed_loop_to_floor"] == res["closed_loop_us"]["median"] / res["floor_us"]["median"]
    assert r["native_loop_to_step"] == res["native_loop_us"]["median"] / res["native_step_us"]["median"]
    assert "sweep" not in res                                  # --quick leaves the sweep out
    m = res["machine"]
    assert m["cores"] >= 1 and m["python"].count(".") == 2 and m["numpy"] and m["cpu"]


def test_the_readme_block_is_generated_from_the_recorded_run():
    recorded = json.loads(bench.BENCH_JSON.read_text())
    text = bench.README.read_text()
    block = text.split(bench.MARK_BEGIN, 1)[1].split(bench.MARK_END, 1)[0].strip()
    assert block == bench.readme_block(recorded)
    for key in ("native_step_us", "native_fmu_step_us", "core_step_us"):
        assert f"{recorded[key]['median']:.2f}" in block


def test_write_results_regenerates_only_the_block(tmp_path):
    readme, record = tmp_path / "README.md", tmp_path / "bench.json"
    readme.write_text(f"intro\n{bench.MARK_BEGIN}\nold numbers\n{bench.MARK_END}\nrest\n")
    res = json.loads(bench.BENCH_JSON.read_text())
    bench.write_results(res, readme, record)
    assert readme.read_text() == f"intro\n{bench.MARK_BEGIN}\n{bench.readme_block(res)}\n{bench.MARK_END}\nrest\n"
    assert json.loads(record.read_text()) == res


def test_the_floor_records_the_same_columns_as_the_loop(tmp_path):
    fmus = bench._fmus(tmp_path)
    R = paper_reference(3)
    inputs = {("controller", f"r[{i + 1}]"): R[:, i] for i in range(2)}
    columns = []
    for ctrl, plant in ((fmus["controller_native"], fmus["plant_native"]), (fmus["pass_c"], fmus["pass_p"])):
        conns = bench._connections()
        table = Master([FMUSpec("controller", ctrl), FMUSpec("plant", plant)], conns, 1.0).run(
            3, inputs, record=bench.RECORDED)
        columns.append(list(table.names))
        assert np.all(np.isfinite(table["y[1]"]))
    assert columns[0] == columns[1] == ["time", "u[1]", "u[2]", "y[1]", "y[2]"]
