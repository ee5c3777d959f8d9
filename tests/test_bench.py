"""`hyperstable bench --quick --json`: the structure of its output (no timing is asserted)."""
import json
import subprocess
import sys


def _triple(d):
    return set(d) == {"median", "min", "max"} and d["min"] <= d["median"] <= d["max"] and d["min"] > 0


def test_bench_quick_json_structure():
    proc = subprocess.run([sys.executable, "-m", "hyperstable", "bench", "--quick", "--json"],
                          capture_output=True, text=True, timeout=600)
    assert proc.returncode == 0, proc.stderr
    res = json.loads(proc.stdout)
    for key in ("core_step_us", "fmu_step_us", "closed_loop_us", "floor_us"):
        assert _triple(res[key]), key
    assert set(res["scaling"]) == {"1", "2", "4", "8", "16"}
    assert all(_triple(v) for v in res["scaling"].values())
    assert isinstance(res["rss_growth_mb"], float)
    m = res["machine"]
    assert m["cores"] >= 1 and m["python"].count(".") == 2 and m["numpy"] and m["cpu"]
    r = res["ratios"]
    assert abs(r["fmu_to_core"] - res["fmu_step_us"]["median"] / res["core_step_us"]["median"]) < 1e-9
    assert abs(r["closed_loop_to_floor"] - res["closed_loop_us"]["median"] / res["floor_us"]["median"]) < 1e-9
