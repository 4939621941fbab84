"""Mutation testing of the core and feature modules with mutmut
(``pip install -e '.[test,mutation]'``).

    python3 tests/mutation.py                 # the core modules (25-35 min on 2 cores)
    python3 tests/mutation.py timewarp amc    # some modules
    python3 tests/mutation.py --features      # the feature modules (edit, retarget, ...; 26 min)
    python3 tests/mutation.py --report        # the table of what has run, and its survivors
    python3 tests/mutation.py --keep amc      # reuse results of mutants whose code is unchanged

mutmut plants one small bug at a time in a module and runs the tests that reach the mutated
function. A mutant no test notices "survives". Each module runs in a work folder of its own,
``.mutation/MODULE/`` (a copy of the project whose ``[tool.mutmut]`` mutates that module
only), against the test files of ``TESTS[MODULE]``: the ones written for that module's
behaviour. The rest of the suite reaches every module too (most tests convert or retime a
take): run against all of it, the core set took hours, and a module's score would not say
whether its own tests catch its bugs. The README records the scores. This prints, per
module, how many mutants were killed out of those not marked equivalent in
``tests/mutation_equivalent.json`` (mutant name -> why no test can tell it apart), the
survivors, listed equivalents that a test kills (stale entries), and each module's time.
"""

from __future__ import annotations

import json
import os
import re
import shutil
import subprocess
import sys
import time
from collections import Counter
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
WORK = ROOT / ".mutation"

#: Module -> the test files run against its mutants.
TESTS = {
    "amc": ["test_amc_messages.py", "test_reader.py", "test_hardening.py"],
    "asf": ["test_asf_messages.py", "test_reader.py", "test_hardening.py"],
    "kinematics": ["test_kinematics.py", "test_reader.py", "test_rotations.py",
                   "test_reading_back.py"],
    "rotations": ["test_rotations.py", "test_kinematics.py", "test_reading_back.py"],
    "timewarp": ["test_time_maps.py", "test_retime_rules.py", "test_retime.py"],
    "sampling": ["test_sampling.py", "test_reading_back.py", "test_retime.py"],
    "retime": ["test_retime.py", "test_retime_messages.py", "test_retime_rules.py",
               "test_reading_back.py"],
    "author": ["test_convert.py", "test_shot.py"],
    "validate": ["test_validate.py", "test_validate_messages.py", "test_reading_back.py"],
    "joints": ["test_kinematics.py", "test_convert.py"],
    "placement": ["test_shot.py"],
    # the feature modules
    "edit": ["test_edit.py", "test_edit_messages.py", "test_edit_rules.py"],
    "contacts": ["test_edit_rules.py", "test_edit.py", "test_retarget.py"],
    "retarget": ["test_retarget.py", "test_retarget_messages.py", "test_jointmaps.py"],
    "layering": ["test_layering.py", "test_retime.py", "test_edit.py", "test_retarget.py",
                 "test_validate_messages.py"],
    "jointmaps": ["test_jointmaps.py", "test_retarget.py"],
}
CORE = ["amc", "asf", "kinematics", "rotations", "timewarp", "sampling", "retime", "author",
        "validate", "joints", "placement"]
FEATURES = ["edit", "contacts", "retarget", "layering", "jointmaps"]

#: Tests left out everywhere: Blender and process pools (slow, and they test the core
#: modules through paths other tests cover directly), GIFs, the import-order test.
PYTEST_ARGS = ["-p", "no:cacheprovider", "-q", "-x", "-m", "not blender and not processes",
               "--deselect", "tests/test_hardening.py::test_a_bad_dask_scheduler_is_a_message"]

COPY = ["mocap2usd", "tests", "samples", "benchmarks"]


def _toml_list(items) -> str:
    return "[" + ", ".join(json.dumps(str(i)) for i in items) + "]"


def module_path(module: str) -> str:
    """The module's file inside the project (``amc`` -> ``mocap2usd/read/amc.py``)."""
    found = sorted(p.relative_to(ROOT).as_posix() for p in (ROOT / "mocap2usd").rglob(f"{module}.py"))
    if len(found) != 1:
        raise SystemExit(f"mutation.py: {len(found)} files are named {module}.py in mocap2usd/")
    return found[0]


def dotted(module: str) -> str:
    """The module's import name (``amc`` -> ``mocap2usd.read.amc``), as mutmut names mutants."""
    return module_path(module)[:-3].replace("/", ".")


def prepare(module: str) -> Path:
    """Bring ``.mutation/MODULE/`` up to date with the project; return it."""
    work = WORK / module
    work.mkdir(parents=True, exist_ok=True)
    for name in COPY:
        # copy2 keeps times, so mutmut sees unchanged files as unchanged
        shutil.copytree(ROOT / name, work / name, dirs_exist_ok=True, copy_function=shutil.copy2,
                        ignore=shutil.ignore_patterns("__pycache__", "*.pyc"))
    pyproject = (ROOT / "pyproject.toml").read_text()
    pyproject = re.sub(r"(?ms)^\[tool\.mutmut\]$.*?(?=^\[|\Z)", "", pyproject)
    pyproject += (
        "\n[tool.mutmut]\n"
        'source_paths = ["mocap2usd/"]\n'
        f'only_mutate = ["{module_path(module)}"]\n'
        f"pytest_add_cli_args = {_toml_list(PYTEST_ARGS)}\n"
        f"pytest_add_cli_args_test_selection = "
        f"{_toml_list('tests/' + t for t in TESTS[module])}\n"
        'also_copy = ["samples/", "benchmarks/"]\n')
    target = work / "pyproject.toml"
    if not target.is_file() or target.read_text() != pyproject:
        target.write_text(pyproject)
    return work


def run(module: str, children: int, keep: bool = False) -> float:
    """Run mutmut on one module; return the seconds it took. mutmut keeps each mutant's
    result until the mutated function changes, not when the tests do, so unless ``keep``
    the module's earlier results are dropped first and every mutant runs again."""
    work = prepare(module)
    if not keep:
        shutil.rmtree(work / "mutants", ignore_errors=True)
        (work / "mutmut-stats.json").unlink(missing_ok=True)
    env = dict(os.environ)
    shared = ROOT.parent / "shared"
    if shared.is_dir():         # the copy in mutants/ would look for ../shared beside it
        env.setdefault("MOCAP2USD_SHARED", str(shared))
    start = time.monotonic()
    subprocess.run(["mutmut", "run", "--max-children", str(children), f"{dotted(module)}.*"],
                   cwd=work, env=env, stdout=subprocess.DEVNULL)
    took = time.monotonic() - start
    (work / "seconds").write_text(f"{took:.0f}\n")
    return took


def results(module: str) -> dict:
    """{mutant name: status} from mutmut's own record of one module."""
    work = WORK / module
    if not (work / "mutants").is_dir():
        return {}
    proc = subprocess.run(["mutmut", "results", "--all", "true"], cwd=work,
                          capture_output=True, text=True)
    out = {}
    for line in proc.stdout.splitlines():
        m = re.match(r"\s*(\S+):\s*(\w[\w ]*)\s*$", line)
        if m and m.group(1).startswith(f"{dotted(module)}."):
            out[m.group(1)] = m.group(2).strip()
    return out


def report(modules) -> list[str]:
    """The table's rows and the survivors, for the modules that have run."""
    equivalent = json.loads((ROOT / "tests" / "mutation_equivalent.json").read_text())
    rows = [f"{'module':12s} {'run':>9s} {'killed':>7s} {'survived':>9s} {'equivalent':>11s} "
            f"{'score':>7s} {'minutes':>8s}"]
    left, stale = [], []
    for m in modules:
        status = results(m)
        run_ = {k: v for k, v in status.items() if v != "not checked"}
        counts = Counter("equivalent" if k in equivalent else v for k, v in run_.items())
        killed = counts.get("killed", 0) + counts.get("timeout", 0)
        survived = counts.get("survived", 0) + counts.get("no tests", 0)
        total = killed + survived
        score = f"{100 * killed / total:.1f}%" if total else "-"
        seconds = WORK / m / "seconds"
        minutes = f"{int(seconds.read_text()) / 60:.1f}" if seconds.is_file() else "-"
        rows.append(f"{m:12s} {len(run_):4d}/{len(status):<4d} {killed:7d} {survived:9d} "
                    f"{counts.get('equivalent', 0):11d} {score:>7s} {minutes:>8s}")
        left += sorted(k for k, v in run_.items()
                       if v in ("survived", "no tests") and k not in equivalent)
        # a listed mutant some test kills is no equivalent: after a change to its function
        # the number names another mutation, so the entry is stale
        stale += sorted(k for k, v in run_.items() if k in equivalent and v != "survived")
    if stale:
        rows += ["", "listed as equivalent, but not a survivor (stale entries: mutant numbers "
                     "change when their function does):"]
        rows += [f"  {name}" for name in stale]
    if left:
        rows += ["", "survivors (cd .mutation/MODULE && mutmut show NAME shows the change):"]
        rows += [f"  {name}" for name in left]
    return rows


def main(argv=None) -> int:
    args = list(argv if argv is not None else sys.argv[1:])
    report_only = "--report" in args        # print the table of what has run, run nothing
    features = "--features" in args
    keep = "--keep" in args                 # reuse results of mutants whose code is unchanged
    modules = [a for a in args if not a.startswith("--")]
    unknown = [m for m in modules if m not in TESTS]
    if unknown:
        print(f"mutation.py: no such module {', '.join(unknown)} (one of {', '.join(TESTS)})",
              file=sys.stderr)
        return 2
    modules = modules or (FEATURES if features else CORE)
    children = os.cpu_count() or 2
    start = time.monotonic()
    for m in [] if report_only else modules:
        took = run(m, children, keep)
        print(f"{m}: {took / 60:.1f} min", flush=True)
    if not report_only:
        print(f"all: {(time.monotonic() - start) / 60:.1f} min")
    print("\n".join(report(modules)))
    return 0


if __name__ == "__main__":
    sys.exit(main())
