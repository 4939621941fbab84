"""One vocabulary per surface: the library's messages name parameters (``speed``,
``mode='bake'``), the command line's name flags (``--speed``, ``--mode bake``). Library
messages mark each name (``<<speed>>``) and the command line renders the marks as flags, so
a message written with a bare ``--flag`` or ``name=value`` would speak the wrong words on one
of the two surfaces."""

from __future__ import annotations

import ast
import re

import pytest

from conftest import ROOT, SAMPLE_AMC, SAMPLE_ASF
from mocap2usd.cli import main

#: The calls that make a message a user reads.
MESSAGE_CALLS = {"UsageError", "ConversionError", "ParseError", "located_warning",
                 "MarkedText"}
FLAG = re.compile(r"(?<![\w-])--[a-z][a-z-]*")
PARAMETER = re.compile(r"\b[a-z_]+=(?:'|\d|True\b|False\b)")


def _messages(path):
    """[(line, the text of one message call's string parts)] of a module."""
    tree = ast.parse(path.read_text())
    found = []
    for node in ast.walk(tree):
        if not isinstance(node, ast.Call):
            continue
        name = node.func.id if isinstance(node.func, ast.Name) else getattr(node.func, "attr",
                                                                            "")
        if name in MESSAGE_CALLS:
            text = "".join(n.value for n in ast.walk(node)
                           if isinstance(n, ast.Constant) and isinstance(n.value, str))
            found.append((node.lineno, text))
    return found


def _unmarked(text: str) -> str:
    # marks render per surface; a whole command line to type ('mocap2usd retime --refresh
    # L') is the same on both
    return re.sub(r"'mocap2usd [^']*'", "", re.sub(r"<<[^<>]*>>", "", text))


LIBRARY = sorted(p for p in (ROOT / "mocap2usd").rglob("*.py") if p.name != "cli.py")


@pytest.mark.parametrize("module", LIBRARY, ids=lambda p: str(p.relative_to(ROOT)))
def test_no_library_message_names_a_flag_or_a_parameter_unmarked(module):
    bad = [(line, m) for line, text in _messages(module)
           for m in FLAG.findall(_unmarked(text)) + PARAMETER.findall(_unmarked(text))]
    assert not bad, f"{module}: unmarked names in messages (mark them <<name>>): {bad}"


def test_no_command_line_message_names_a_parameter():
    bad = [(line, m) for line, text in _messages(ROOT / "mocap2usd" / "cli.py")
           for m in PARAMETER.findall(_unmarked(text))]
    assert not bad, bad


def test_one_message_in_each_vocabulary(tmp_path, capsys):
    from mocap2usd.commands.retime import retime
    from mocap2usd.errors import UsageError
    take = tmp_path / "t.usdc"
    assert main(["convert", str(SAMPLE_ASF), str(SAMPLE_AMC), "-o", str(take)]) == 0
    with pytest.raises(UsageError) as e:
        retime(take, tmp_path / "r.usdc", keys=[(10, 20)], speed=2)
    library = str(e.value)
    capsys.readouterr()
    assert main(["retime", str(take), "-o", str(tmp_path / "r.usdc"), "--key", "10:20",
                 "--speed", "2"]) == 2
    cli = capsys.readouterr().err
    assert "keys" in library and "--" not in library
    assert "--key" in cli and "keys=" not in cli and "speed=" not in cli
