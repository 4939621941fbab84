"""Shared fixtures: the real takes in ../shared/data (tests skip when it is absent)."""

from __future__ import annotations

import json
import os
import re
import subprocess
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
SHARED = Path(os.environ.get("MOCAP2USD_SHARED", ROOT.parent / "shared"))
DATA = SHARED / "data"
REFERENCE = SHARED / "reference"

#: (asf, amc, frames) for every take in ../shared/data, as its README lists them.
PAIRS = [
    ("cmu-fairmotion/01.asf", "cmu-fairmotion/01_01.amc", 2751),
    ("cmu-fairmotion/11.asf", "cmu-fairmotion/11_01.amc", 597),
    ("cmu-usc-csci520/07-walk.asf", "cmu-usc-csci520/07_05-walk.amc", 517),
    ("cmu-usc-csci520/09-run.asf", "cmu-usc-csci520/09_06-run.amc", 141),
    ("cmu-usc-csci520/131-dance.asf", "cmu-usc-csci520/131_04-dance.amc", 1086),
    ("cmu-usc-csci520/135-martialArts.asf", "cmu-usc-csci520/135_06-martialArts.amc", 3261),
    ("cmu-roboschool/12.asf", "cmu-roboschool/02_01.amc", 343),
    ("nctu-case/Skeleton.asf", "nctu-case/punch_kick.amc", 450),
    ("nctu-case/Skeleton.asf", "nctu-case/running.amc", 148),
    ("nctu-case/Skeleton.asf", "nctu-case/IK.amc", 1),
    ("cmu-usc-csci520/07-walk.asf", "dm-control/zeros.amc", 7),
    ("hdm05/HDM_dg.asf", "hdm05/HDM_dg_06-03_03_120.amc", 202),
]

#: Named shared takes: (asf, amc) relative to ../shared/data.
SHARED_TAKES = {
    "07_05-walk": ("cmu-usc-csci520/07-walk.asf", "cmu-usc-csci520/07_05-walk.amc"),
    "09_06-run": ("cmu-usc-csci520/09-run.asf", "cmu-usc-csci520/09_06-run.amc"),
    "punch_kick": ("nctu-case/Skeleton.asf", "nctu-case/punch_kick.amc"),
    "131_04-dance": ("cmu-usc-csci520/131-dance.asf", "cmu-usc-csci520/131_04-dance.amc"),
    "hdm05": ("hdm05/HDM_dg.asf", "hdm05/HDM_dg_06-03_03_120.amc"),
    "zeros": ("cmu-usc-csci520/07-walk.asf", "dm-control/zeros.amc"),
}


def shared(name):
    """(asf, amc) paths of a named shared take (skips when ../shared is absent)."""
    asf, amc = SHARED_TAKES[name]
    return data_path(asf), data_path(amc)


needs_data = pytest.mark.skipif(not DATA.is_dir(),
                                reason=f"shared test data not found at {DATA}")


def data_path(rel: str) -> Path:
    if not DATA.is_dir():
        pytest.skip(f"shared test data not found at {DATA}")
    return DATA / rel


def reference_for(asf: str, amc: str):
    """The reference FK figures for a pair, or None (skips when the folder is absent)."""
    if not REFERENCE.is_dir():
        pytest.skip(f"shared reference figures not found at {REFERENCE}")
    name = f"{Path(amc).stem}.{Path(asf).stem}.json"
    p = REFERENCE / name
    return json.loads(p.read_text()) if p.is_file() else None


def _under_mutmut() -> bool:
    return bool(os.environ.get("MUTANT_UNDER_TEST"))


def module_scope(fixture_name, config):
    """Scope of a fixture that writes a take for a module's tests: the module, except under
    mutmut, where each test makes its own. mutmut runs, for a mutant, the tests that reached
    the mutated code; a shared take is written during the first test only, so the others
    that check it would never run against a mutant of the code that wrote it."""
    return "function" if _under_mutmut() else "module"


def session_scope(fixture_name, config):
    """Like :func:`module_scope`, for a fixture shared by the whole session."""
    return "function" if _under_mutmut() else "session"


@pytest.fixture(params=PAIRS, ids=[Path(p[1]).stem for p in PAIRS])
def pair(request):
    asf, amc, frames = request.param
    return data_path(asf), data_path(amc), frames


#: The bundled sample (always present): the default take for tests that need no real data.
SAMPLE_ASF = ROOT / "samples" / "walk.asf"
SAMPLE_AMC = ROOT / "samples" / "walk.amc"
SAMPLE_FRAMES = 240

#: Takes the generic tests run on: the sample always, a real take when ../shared is there.
GENERIC_TAKES = {"walk-sample": (SAMPLE_ASF, SAMPLE_AMC),
                 "punch_kick": SHARED_TAKES["punch_kick"]}


def take_sources(name):
    """(asf, amc) paths of one of GENERIC_TAKES (skips a shared one when it is absent)."""
    asf, amc = GENERIC_TAKES[name]
    if name == "walk-sample":
        return asf, amc
    return data_path(asf), data_path(amc)


@pytest.fixture(scope=module_scope, params=list(GENERIC_TAKES))
def take(request, tmp_path_factory):
    """A converted take (.usdc) in a folder of its own: the sample, then punch_kick."""
    from mocap2usd import convert
    asf, amc = take_sources(request.param)
    out = tmp_path_factory.mktemp(request.param) / f"{request.param}.usdc"
    convert(asf, amc, out)
    return out


@pytest.fixture(scope=session_scope)
def sample_take(tmp_path_factory):
    """The bundled sample converted with the defaults (.usdc)."""
    from mocap2usd import convert
    out = tmp_path_factory.mktemp("sample") / "walk.usdc"
    convert(SAMPLE_ASF, SAMPLE_AMC, out)
    return out


def pytest_sessionfinish(session):
    """Under mutmut, remove this session's temporary folder as it ends: mutmut runs each
    mutant's tests in a forked process that leaves without pytest's own clean-up at exit,
    and thousands of kept folders of written takes fill the disk."""
    if os.environ.get("MUTANT_UNDER_TEST"):
        import shutil
        factory = getattr(session.config, "_tmp_path_factory", None)
        base = getattr(factory, "_basetemp", None) if factory is not None else None
        if base is not None:
            shutil.rmtree(base, ignore_errors=True)


# --- the ufbx corpus ---------------------------------------------------------------------------

def _ufbx_data():
    """The ufbx repository's data/ folder: MOCAP2USD_UFBX_DATA, or the fetched mirror."""
    given = os.environ.get("MOCAP2USD_UFBX_DATA")
    if given:
        return Path(given)
    mirror = ROOT.parent / ".mirror" / "ufbx+ufbx" / "repo"
    return mirror if mirror.is_dir() else None


@pytest.fixture(scope=session_scope)
def ufbx_files(tmp_path_factory):
    found = _ufbx_data()
    if found is None:
        pytest.skip("the ufbx test corpus is not here (fetch github:ufbx/ufbx, or set "
                    "MOCAP2USD_UFBX_DATA to its data/ folder)")
    if (found / "data").is_dir() or found.name == "data":
        folder = found / "data" if (found / "data").is_dir() else found
        return sorted(folder.glob("*.fbx"))
    out = tmp_path_factory.mktemp("ufbx")          # a bare mirror: take the files out of git
    names = subprocess.run(["git", "-C", str(found), "ls-tree", "-r", "--name-only", "HEAD",
                            "data/"], capture_output=True, text=True, check=True).stdout.split()
    files = []
    for name in names:
        if name.endswith(".fbx"):
            blob = subprocess.run(["git", "-C", str(found), "show", f"HEAD:{name}"],
                                  capture_output=True, check=True).stdout
            (out / Path(name).name).write_bytes(blob)
            files.append(out / Path(name).name)
    return sorted(files)


def intrude_on_save(monkeypatch, out, text="another run's\n"):
    """Make every layer save also write ``text`` at ``out``: another run putting a file
    where this one is about to put its output."""
    from pxr import Sdf
    save = Sdf.Layer.Save

    def save_and_intrude(self, force=False):
        Path(out).write_text(text)
        return save(self, force)
    monkeypatch.setattr(Sdf.Layer, "Save", save_and_intrude)


#: How the USD library prints a diagnostic of its own on stderr ("Warning: in _ReportErrors
#: at line 3326 of .../stage.cpp -- ..."): what no command may let through raw.
_USD_RAW = re.compile(r"^(?:Warning|Error|Coding Error|Runtime Error|Fatal Error|Status): "
                      r"in \S+ at line \d+ of ", re.M)


def pytest_configure(config):
    config.addinivalue_line("markers", "usd_warnings_expected: the test's own pxr calls make "
                                       "USD print (not the product's)")


@pytest.hookimpl(hookwrapper=True)
def pytest_runtest_makereport(item, call):
    """Fail a test during which the USD library printed a raw diagnostic on stderr: every
    command folds what USD says into its own messages."""
    outcome = yield
    report = outcome.get_result()
    if call.when != "call" or not report.passed or \
            item.get_closest_marker("usd_warnings_expected"):
        return
    raw = _USD_RAW.search(report.capstderr or "")
    if raw:
        line = (report.capstderr[raw.start():].splitlines() or [""])[0]
        report.outcome = "failed"
        report.longrepr = f"the USD library printed a raw diagnostic on stderr:\n  {line}"
