"""The checked-in stub of the compiled core (core_cpp/python/cube3/_core/*.pyi, which mypy and
editors read) is what pybind11-stubgen makes of the installed bindings: a binding changed
without `make stubs` fails here."""
import difflib
import subprocess
import sys
from pathlib import Path

import pytest

CHECKED_IN = Path(__file__).resolve().parents[1] / "core_cpp" / "python" / "cube3" / "_core"


def stub_files(folder: Path) -> dict[str, str]:
    return {p.relative_to(folder).as_posix(): p.read_text() for p in sorted(folder.rglob("*.pyi"))}


def test_core_stub_matches_the_bindings(tmp_path):
    pytest.importorskip("pybind11_stubgen", reason="pybind11-stubgen is in the lint extra")
    r = subprocess.run([sys.executable, "-m", "pybind11_stubgen", "cube3._core", "-o", str(tmp_path / "out")],
                       capture_output=True, text=True, timeout=300, cwd=tmp_path)
    assert r.returncode == 0, r.stdout + r.stderr
    fresh, kept = stub_files(tmp_path / "out" / "cube3" / "_core"), stub_files(CHECKED_IN)
    diff = []
    for name in sorted(fresh.keys() | kept.keys()):
        diff += difflib.unified_diff(kept.get(name, "").splitlines(), fresh.get(name, "").splitlines(),
                                     f"checked in: {name}", f"from the bindings: {name}", lineterm="")
    if diff:
        pytest.fail("core_cpp/python/cube3/_core/*.pyi is out of date with the bindings: run `make stubs` "
                    "(after `make build`) and commit the result.\n" + "\n".join(diff[:80]), pytrace=False)
