"""Progress on long work: a bar on a terminal, nothing when piped, nothing with --quiet, and
nothing at all for a library caller that did not ask for it."""

from __future__ import annotations

import io
import os
import pty
import subprocess
import sys
import time

import pytest

from conftest import ROOT, SAMPLE_AMC, SAMPLE_ASF
from mocap2usd import progress
from mocap2usd.cli import main


class _Tty(io.StringIO):
    def isatty(self):
        return True


def _long_amc(path, frames):
    """The sample's frames repeated and renumbered to ``frames`` frames."""
    lines = SAMPLE_AMC.read_text().splitlines()
    first = next(k for k, ln in enumerate(lines) if ln.strip().isdigit())
    poses, pose = [], None
    for ln in lines[first:]:
        if ln.strip().isdigit():
            pose = []
            poses.append(pose)
        else:
            pose.append(ln)
    out = lines[:first]
    for n in range(frames):
        out.append(str(n + 1))
        out += poses[n % len(poses)]
    path.write_text("\n".join(out) + "\n")
    return path


def _under_a_pty(argv, cwd):
    """(exit code, everything the process wrote to its terminal)."""
    pid, fd = pty.fork()
    if pid == 0:                                   # the child: stdout and stderr are the pty
        os.chdir(cwd)
        os.execv(sys.executable, [sys.executable, "-m", "mocap2usd", *argv])
    data = b""
    while True:
        try:
            chunk = os.read(fd, 65536)
        except OSError:
            break
        if not chunk:
            break
        data += chunk
    _, status = os.waitpid(pid, 0)
    return os.waitstatus_to_exitcode(status), data.decode("utf-8", "replace")


@pytest.mark.processes
def test_a_long_convert_on_a_terminal_shows_its_stages_and_a_bar(tmp_path):
    amc = _long_amc(tmp_path / "long.amc", 100_000)
    rc, text = _under_a_pty(["convert", str(SAMPLE_ASF), str(amc), "-o", "long.usdc"],
                            tmp_path)
    assert rc == 0, text
    shown = text.replace("\r\n", "\n").split("\r")
    assert any("mocap2usd convert: forward kinematics:" in s and "frames/s" in s and
               "%|" in s for s in shown)
    assert any("mocap2usd convert: writing:" in s for s in shown)
    assert any(s.startswith("mocap2usd convert: validating long.usdc (") for s in shown)
    # the bars are gone when it ends: the summary is the last line, on its own
    assert shown[-1].lstrip().startswith("wrote long.usdc: long, 100000 frames")


@pytest.mark.processes
def test_piped_a_long_convert_prints_only_its_summary_and_quiet_nothing(tmp_path):
    amc = _long_amc(tmp_path / "long.amc", 20_000)
    run = subprocess.run([sys.executable, "-m", "mocap2usd", "convert", str(SAMPLE_ASF),
                          str(amc), "-o", str(tmp_path / "a.usdc")], capture_output=True,
                         text=True, cwd=ROOT)
    assert run.returncode == 0 and run.stderr == ""
    assert run.stdout.startswith(f"wrote {tmp_path / 'a.usdc'}: long, 20000 frames")
    assert run.stdout.count("\n") == 1
    quiet = subprocess.run([sys.executable, "-m", "mocap2usd", "convert", str(SAMPLE_ASF),
                            str(amc), "-o", str(tmp_path / "b.usdc"), "--quiet"],
                           capture_output=True, text=True, cwd=ROOT)
    assert (quiet.returncode, quiet.stdout, quiet.stderr) == (0, "", "")
    assert (tmp_path / "b.usdc").is_file()


def test_progress_forced_when_piped_shows_the_bar(tmp_path, capsys):
    amc = _long_amc(tmp_path / "long.amc", 30_000)
    assert main(["convert", str(SAMPLE_ASF), str(amc), "-o", str(tmp_path / "a.usdc"),
                 "--progress"]) == 0
    err = capsys.readouterr().err
    assert "mocap2usd convert: forward kinematics:" in err and "frames/s" in err


def test_quiet_and_progress_together_are_refused(tmp_path, capsys):
    with pytest.raises(SystemExit) as e:
        main(["convert", str(SAMPLE_ASF), str(SAMPLE_AMC), "-o", str(tmp_path / "a.usdc"),
              "--quiet", "--progress"])
    assert e.value.code == 2
    assert "not allowed with argument" in capsys.readouterr().err


def test_a_library_caller_sees_no_progress_unless_it_asks(tmp_path, capsys):
    from mocap2usd.commands.convert import convert
    amc = _long_amc(tmp_path / "long.amc", 30_000)
    convert(SAMPLE_ASF, amc, tmp_path / "a.usdc")
    assert capsys.readouterr() == ("", "")
    tty = _Tty()
    with progress.shown("mine", stream=tty, delay=0):
        convert(SAMPLE_ASF, amc, tmp_path / "b.usdc")
    assert "mocap2usd mine: forward kinematics:" in tty.getvalue()


def test_a_stage_counts_to_its_total_and_anything_printed_ends_the_bar(capsys):
    tty = _Tty()
    with progress.shown("demo", stream=tty, delay=0):
        bar = progress.stage("counting", total=10)
        bar.update(9)
        time.sleep(0.25)                   # bars redraw at most every 0.2 s
        bar.update()
        assert "mocap2usd demo: counting: 100%|" in tty.getvalue()
        drawn = len(tty.getvalue())
        print("a line of the command's own")
        # the bar was cleared (a carriage return and blanks) before the line went out
        assert tty.getvalue()[drawn:].strip() == ""
        assert progress.active()
    assert not progress.active()
    assert capsys.readouterr().out == "a line of the command's own\n"


def test_a_stage_with_no_total_shows_its_name_and_time():
    tty = _Tty()
    with progress.shown("demo", stream=tty, delay=0):
        progress.stage("thinking")
        time.sleep(0.7)
    assert "mocap2usd demo: thinking (00:00)" in tty.getvalue()
