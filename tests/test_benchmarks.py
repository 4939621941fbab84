"""The benchmark script's reporting (never its speed: nothing here times anything)."""

from __future__ import annotations

import importlib.util
from pathlib import Path

from conftest import ROOT


def _bench():
    spec = importlib.util.spec_from_file_location("bench", ROOT / "benchmarks" / "bench.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_every_command_the_benchmark_measures_has_its_reason_if_it_misses(tmp_path):
    """A row over convert's prints why (and its floors): no command of ``memory`` or
    ``million`` may lack a reason to print."""
    bench = _bench()
    runs = bench._runs(["mocap2usd"], tmp_path, tmp_path / "t.amc", tmp_path / "t.usdc",
                       1000, "memory")
    labels = [label for label, *_ in runs]
    assert labels[0] == "convert" and len(labels) == 17
    assert [label for label in labels[1:] if not bench.WHY.get(label)] == []
    assert bench.READS_NO_TAKE <= set(labels) and bench.WRITES_NO_TAKE <= set(labels)
    assert not bench.READS_NO_TAKE & bench.WRITES_NO_TAKE


def test_a_missed_target_says_so_and_why(capsys):
    bench = _bench()
    assert bench.line("a rate", 10.0, "frames/s", "read") is False
    assert bench.line("a ratio", 0.5, "x", "wall/convert") is True
    assert bench.line("untargeted", 3.0, "s") is None
    bench.why_not("because")
    out = capsys.readouterr().out.splitlines()
    assert out[0].endswith("target >= 50,000 frames/s: NOT MET")
    assert out[1].endswith("target <= 1 x: met")
    assert out[3] == "    why not met: because"
