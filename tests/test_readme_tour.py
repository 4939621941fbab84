"""The README's tour and its Python block, run as written: a newcomer's first commands must
work on the bundled sample and the shipped character, and the README must stay short."""

from __future__ import annotations

import re
import shlex

import pytest
from pxr import Usd

from conftest import ROOT, data_path
from mocap2usd.cli import main

README = ROOT / "README.md"


def _block(after: str, lang: str) -> str:
    text = README.read_text()
    found = re.search(re.escape(after) + r".*?```" + lang + r"\n(.*?)```", text, flags=re.S)
    assert found, f"the README has no {lang} block after {after!r}"
    return found.group(1)


def test_the_readme_is_for_users_and_short():
    text = README.read_text()
    assert len(text.splitlines()) <= 250
    for doc in ("guide", "reliability", "conventions", "benchmarks", "development"):
        assert f"(docs/{doc}.md" in text and (ROOT / "docs" / f"{doc}.md").is_file()


def test_the_readme_tour_runs_as_written(tmp_path, monkeypatch, capsys):
    pytest.importorskip("matplotlib")
    (tmp_path / "samples").symlink_to(ROOT / "samples", target_is_directory=True)
    monkeypatch.chdir(tmp_path)
    lines = [line for line in _block("<!-- tour -->", "sh").splitlines() if line.strip()]
    assert len(lines) >= 8 and all(line.startswith("mocap2usd ") for line in lines)
    for line in lines:
        capsys.readouterr()
        rc = main(shlex.split(line)[1:])
        out = capsys.readouterr()
        assert rc == 0, (line, out.err)
        assert "warning" not in out.err, (line, out.err)
    for name in ("walk.usdc", "walk.png", "walk.cycle.usdc", "rigify.usdc", "walk.rigify.usdc",
                 "walk.rigify.slow.usdc", "walk.rigify.slow.bvh"):
        assert (tmp_path / name).is_file(), name
    stage = Usd.Stage.Open(str(tmp_path / "walk.rigify.slow.usdc"))
    cycle = Usd.Stage.Open(str(tmp_path / "walk.cycle.usdc"))
    frames = cycle.GetEndTimeCode() - cycle.GetStartTimeCode()
    assert stage.GetEndTimeCode() - stage.GetStartTimeCode() == pytest.approx(2 * frames, abs=1)
    # the BVH the tour exports is itself a take again
    assert main(["convert", "walk.rigify.slow.bvh", "-o", "again.usdc"]) == 0


def test_the_readme_python_block_runs_as_written(tmp_path, monkeypatch):
    asf = data_path("cmu-usc-csci520/07-walk.asf")
    amc = data_path("cmu-usc-csci520/07_05-walk.amc")
    (tmp_path / "07.asf").symlink_to(asf)
    (tmp_path / "07_05.amc").symlink_to(amc)
    monkeypatch.chdir(tmp_path)
    code = _block("## In Python", "python")
    scope: dict = {}
    exec(compile(code, str(README), "exec"), scope)      # noqa: S102 (the README's own code)
    assert not [f for f in scope["findings"] if f.is_error]
    assert (tmp_path / "07_05.rigify.bvh").is_file()
