"""Errors and located warnings shared by every stage.

Messages from the library name **parameters** (``keys``, ``speed``, ``mode='bake'``); the
command line shows the same messages with **flags** (``--key``, ``--speed``,
``--mode bake``). A message marks each such name as ``<<name>>`` or ``<<name=value>>``;
``str(error)`` renders the Python form and :meth:`MessageError.for_cli` the flag form.
"""

from __future__ import annotations

import os
import re

__all__ = ["ParseError", "ConversionError", "UsageError", "located_warning", "render",
           "MarkedText"]

_NAME = re.compile(r"<<(\w+)(?:=([^<>]*))?>>")


def render(message: str, flags: dict | None = None) -> str:
    """``message`` with its ``<<name>>`` marks as Python names (``flags`` None) or as flags
    (``flags`` maps a parameter to its flag; by default ``--`` + the name with dashes)."""
    def sub(m):
        name, value = m.group(1), m.group(2)
        if flags is None:
            if value is None:
                return name
            if value in ("True", "False") or re.fullmatch(r"-?\d+(\.\d+)?", value):
                return f"{name}={value}"
            return f"{name}='{value}'"
        if value is not None and f"{name}={value}" in flags:
            return flags[f"{name}={value}"]
        flag = flags.get(name, "--" + name.replace("_", "-"))
        return flag if value in (None, "True") else f"{flag} {value}"
    return _NAME.sub(sub, message)


class MessageError(ValueError):
    """Base of our errors: keeps the marked message for :meth:`for_cli`."""

    def __init__(self, message):
        self.template = str(message)
        super().__init__(render(self.template))

    def for_cli(self, flags: dict | None = None) -> str:
        return render(self.template, flags or {})


class ParseError(MessageError):
    """Bad input, located like a compiler error: ``path:line: message``.

    ``path`` is the file, ``line`` its 1-based line number (``None`` when the problem is
    not tied to one line), ``token`` the offending token if there is one.
    """

    def __init__(self, path, line, message, token=None):
        self.path = os.fspath(path) if path is not None else "<input>"
        self.line = line
        self.message = render(message)
        self.token = token
        where = self.path if line is None else f"{self.path}:{line}"
        super().__init__(f"{where}: {message}")


class ConversionError(MessageError):
    """A request that cannot be carried out (invalid result, unusable input layer...)."""


class UsageError(ConversionError):
    """The arguments themselves are unusable (bad option value, refused overwrite).

    The command line reports these with exit code 2, like argparse's own errors.
    """


def located_warning(path, line, message: str) -> str:
    """A compiler-style warning line: ``path:line: warning: message`` (no line: ``path:``);
    ``<<name>>`` marks in it read as parameters in Python and as flags on the command line
    (see :class:`MarkedText`)."""
    path = os.fspath(path)
    where = path if line is None else f"{path}:{line}"
    return MarkedText(f"{where}: warning: {message}")


class MarkedText(str):
    """A warning whose text names parameters: the Python form as the string itself, the
    flag form from :meth:`for_cli` (like :class:`MessageError`)."""

    def __new__(cls, template: str):
        text = super().__new__(cls, render(template))
        text.template = template
        return text

    def for_cli(self, flags: dict | None = None) -> str:
        return render(self.template, flags or {})
