"""Mutation testing of the core modules with mutmut (``pip install -e '.[test,mutation]'``).

    python3 tests/mutation.py                 # every core module (hours on 2 cores: see README)
    python3 tests/mutation.py timewarp amc    # some modules
    python3 tests/mutation.py --report        # the table of what has run, and its survivors

mutmut copies the project into ``mutants/``, plants one small bug at a time in the modules
named in ``[tool.mutmut] only_mutate`` (pyproject.toml) and runs the tests that reach the
mutated function (the fuzz and the multi-process kill tests are deselected: they are slow
and test the same code elsewhere). A mutant no test notices "survives". This prints, per
module, how many mutants were killed out of those not marked equivalent in
``tests/mutation_equivalent.json`` (mutant name -> why no test can tell it apart).
"""

from __future__ import annotations

import json
import os
import re
import subprocess
import sys
from collections import Counter
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
CORE = ["amc", "asf", "kinematics", "rotations", "timewarp", "sampling", "retime", "author",
        "validate", "joints", "placement", "edit", "retarget", "layering", "jointmaps"]


def results() -> dict:
    """{mutant name: status} from mutmut's own record."""
    proc = subprocess.run(["mutmut", "results", "--all", "true"], cwd=ROOT,
                          capture_output=True, text=True)
    out = {}
    for line in proc.stdout.splitlines():
        m = re.match(r"\s*(\S+):\s*(\w[\w ]*)\s*$", line)
        if m:
            out[m.group(1)] = m.group(2).strip()
    return out


def main(argv=None) -> int:
    args = list(argv if argv is not None else sys.argv[1:])
    report_only = "--report" in args        # print the table of what has run, run nothing
    args = [a for a in args if a != "--report"]
    modules = args or CORE
    env = dict(os.environ)
    shared = ROOT.parent / "shared"
    if shared.is_dir():         # the copy in mutants/ would look for ../shared beside it
        env.setdefault("MOCAP2USD_SHARED", str(shared))
    for m in [] if report_only else modules:
        subprocess.run(["mutmut", "run", f"mocap2usd.{m}.*"], cwd=ROOT, env=env)
    equivalent = json.loads((ROOT / "tests" / "mutation_equivalent.json").read_text())
    status = results()
    print(f"{'module':12s} {'killed':>7s} {'survived':>9s} {'equivalent':>11s} {'score':>7s}")
    for m in modules:
        mine = {k: v for k, v in status.items() if k.startswith(f"mocap2usd.{m}.")}
        counts = Counter("equivalent" if k in equivalent else v for k, v in mine.items())
        killed = counts.get("killed", 0) + counts.get("timeout", 0)
        survived = counts.get("survived", 0) + counts.get("no tests", 0)
        total = killed + survived
        score = f"{100 * killed / total:.1f}%" if total else "-"
        print(f"{m:12s} {killed:7d} {survived:9d} {counts.get('equivalent', 0):11d} "
              f"{score:>7s}")
    left = sorted(k for k, v in status.items() if v in ("survived", "no tests")
                  and k not in equivalent and k.split(".")[1] in modules)
    if left:
        print("\nsurvivors (mutmut show NAME shows the change):")
        for name in left:
            print(f"  {name}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
