"""The mutation-testing set-up (tests/mutation.py) points at what exists."""

from __future__ import annotations

import json
import sys

import pytest

from conftest import ROOT

sys.path.insert(0, str(ROOT / "tests"))
import mutation  # noqa: E402

tomllib = pytest.importorskip("tomllib")
EQUIVALENT = ROOT / "tests" / "mutation_equivalent.json"


def test_every_module_and_test_file_named_exists():
    assert set(mutation.CORE) | set(mutation.FEATURES) == set(mutation.TESTS)
    for module, files in mutation.TESTS.items():
        assert (ROOT / mutation.module_path(module)).is_file(), module
        for f in files:
            assert (ROOT / "tests" / f).is_file(), (module, f)


def test_a_work_folder_mutates_its_module_only_and_keeps_the_project(tmp_path, monkeypatch):
    monkeypatch.setattr(mutation, "WORK", tmp_path)
    work = mutation.prepare("sampling")
    config = tomllib.loads((work / "pyproject.toml").read_text())
    assert config["project"] == tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]
    mut = config["tool"]["mutmut"]
    assert mut["only_mutate"] == ["mocap2usd/motion/sampling.py"]
    assert mut["pytest_add_cli_args_test_selection"] == [
        f"tests/{f}" for f in mutation.TESTS["sampling"]]
    assert (work / "mocap2usd" / "motion" / "sampling.py").read_bytes() == \
        (ROOT / "mocap2usd" / "motion" / "sampling.py").read_bytes()
    assert not list(work.rglob("__pycache__"))


def test_every_listed_equivalent_names_a_module_and_a_reason():
    equivalent = json.loads((ROOT / "tests" / "mutation_equivalent.json").read_text())
    for name, why in equivalent.items():
        assert name.split(".")[2] in mutation.TESTS and "__mutmut_" in name, name
        assert isinstance(why, str) and len(why) > 15, name


def test_an_unknown_module_is_refused(capsys):
    assert mutation.main(["nosuch", "--report"]) == 2
    assert "no such module nosuch" in capsys.readouterr().err


def test_a_test_file_named_after_a_module_runs_against_its_mutants():
    for module, files in mutation.TESTS.items():
        for own in (f"test_{module}.py", f"test_{module}_messages.py"):
            if (ROOT / "tests" / own).is_file():
                assert own in files, (module, own)


def test_the_report_flags_a_listed_equivalent_that_a_test_kills(monkeypatch):
    """Mutant numbers follow the code: after a change to a function, an entry may name
    another mutation, and one that is killed cannot be equivalent."""
    listed = sorted(k for k in json.loads(EQUIVALENT.read_text()) if ".amc." in k)[:2]
    status = {listed[0]: "killed", listed[1]: "survived", "mocap2usd.read.amc.x_f__mutmut_1":
              "killed", "mocap2usd.read.amc.x_f__mutmut_2": "survived"}
    monkeypatch.setattr(mutation, "results", lambda module: status)
    rows = mutation.report(["amc"])
    assert rows[1].split()[1:6] == ["4/4", "1", "1", "2", "50.0%"]
    stale = rows.index(next(r for r in rows if r.startswith("listed as equivalent")))
    assert rows[stale + 1] == f"  {listed[0]}"
    assert rows[-1] == "  mocap2usd.read.amc.x_f__mutmut_2"
