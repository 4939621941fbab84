"""Errors and warnings shared by every stage."""

from __future__ import annotations

import os


class ParseError(ValueError):
    """Bad input, located like a compiler error: ``path:line: message``.

    ``path`` is the file, ``line`` its 1-based line number (``None`` when the problem is
    not tied to one line), ``token`` the offending token if there is one.
    """

    def __init__(self, path, line, message, token=None):
        self.path = os.fspath(path) if path is not None else "<input>"
        self.line = line
        self.message = message
        self.token = token
        where = self.path if line is None else f"{self.path}:{line}"
        super().__init__(f"{where}: {message}")


class ConversionError(ValueError):
    """A request that cannot be carried out (invalid result, unusable input layer...)."""


class UsageError(ConversionError):
    """The arguments themselves are unusable (bad option value, refused overwrite).

    The command line reports these with exit code 2, like argparse's own errors.
    """


def decode_text(data: bytes) -> str:
    """Decode file bytes: UTF-8 (BOM stripped) if valid, else Latin-1, which never fails."""
    if data.startswith(b"\xef\xbb\xbf"):
        data = data[3:]
    try:
        return data.decode("utf-8")
    except UnicodeDecodeError:
        return data.decode("latin-1")
