"""``hyperstable validate`` runs the FMU in a clean subprocess, as a non-Python host would."""
from __future__ import annotations

import zipfile

from controller_fmu.validate import validate_fmu


def test_validate_reports_what_a_clean_host_lacks(backend, fault_fmus, tmp_path):
    good = fault_fmus(backend, "controller")
    assert validate_fmu(good) == []
    if backend != "python":
        return
    broken = tmp_path / "Broken.fmu"
    with zipfile.ZipFile(good) as zin, zipfile.ZipFile(broken, "w") as zout:
        for item in zin.infolist():
            data = zin.read(item.filename)
            if item.filename == "resources/python_runtime.txt":
                data = b"\n".join(b"lib=/nonexistent/libpython3.99.so" if l.startswith(b"lib=") else l
                                  for l in data.splitlines()) + b"\n"
            zout.writestr(item, data)
    problems = validate_fmu(broken)
    assert any("clean process" in p and "/nonexistent/libpython3.99.so" in p for p in problems), problems
