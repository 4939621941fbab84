"""Per-take settings for batch: a ``takes.toml`` beside the library that gives folders and
single takes their own conversion options (libraries mix sources: one folder at 100 fps in
millimetres, another at 120 fps in inches).

The file is TOML. A table's name is a folder or a take, relative to the library's folder
(``/`` between folders, any case of extension); ``[defaults]`` applies to every take. A
take takes the defaults, then each folder above it from the top down, then its own table:
the most specific value wins, and every value in the file wins over the batch's own
options. ::

    [defaults]
    fps = 120

    ["vicon"]                        # every take below LIBRARY/vicon
    fps = 100
    meters-per-unit = 0.001

    ["vicon/Forrest.Jumping.amc"]    # one take
    start-frame = 1001
    name = "forrest_jump"

Keys (``-`` or ``_`` alike): ``fps``, ``rate``, ``start-frame``, ``up-axis``, ``units``,
``meters-per-unit``, ``missing``, ``gaps``, ``joint-orient``, ``proxy``, ``proxy-purpose``,
``ground``, ``origin`` (the :class:`~mocap2usd.options.ConvertOptions` fields, as
``convert`` takes them) and ``name`` (the take's root prim, a take's table only).
"""

from __future__ import annotations

import re
import sys
from dataclasses import dataclass, field, fields
from pathlib import Path

from ..errors import ParseError, UsageError
from ..options import ConvertOptions
from .text import decode_text

__all__ = ["TakeSettings", "read_settings", "SETTINGS_NAME", "KEYS"]

#: The settings file batch looks for in the library's folder.
SETTINGS_NAME = "takes.toml"
#: Keys a table may hold: ConvertOptions' fields, and ``name``.
KEYS = tuple(f.name for f in fields(ConvertOptions)) + ("name",)

_HEADER = re.compile(r'^\s*\[\s*("(?:[^"\\]|\\.)*"|\'[^\']*\'|[A-Za-z0-9_.\-/]+)\s*\]')
_KEY = re.compile(r'^\s*("(?:[^"\\]|\\.)*"|[A-Za-z0-9_\-]+)\s*=')


@dataclass
class TakeSettings:
    """The settings file of one library: ``tables`` {relative path (lower case, ``/``):
    {option: value}} with ``lines`` {(path, option): line} for messages; ``path`` the file."""

    path: Path
    defaults: dict = field(default_factory=dict)
    tables: dict = field(default_factory=dict)
    lines: dict = field(default_factory=dict)
    used: set = field(default_factory=set)

    def for_take(self, rel: str, options: ConvertOptions) -> tuple:
        """(options, name or None) for the take at ``rel`` (relative to the library):
        ``options`` with the defaults, each folder above it and its own table applied.
        ParseError naming the line of a value the options refuse."""
        key = rel.replace("\\", "/").lower()
        parts = key.split("/")
        chain = [("defaults", self.defaults)]
        for n in range(1, len(parts) + 1):
            sub = "/".join(parts[:n])
            if sub in self.tables:
                chain.append((sub, self.tables[sub]))
                self.used.add(sub)
        merged, where = {}, {}
        for table, values in chain:
            for k, v in values.items():
                merged[k], where[k] = v, table
        name = merged.pop("name", None)
        if name is not None and where["name"] != key:
            raise ParseError(self.path, self.lines.get((where["name"], "name")),
                             f"[{where['name']}] is a folder: a name belongs to one take's "
                             f"table (it would name every take below it {name!r})",
                             token="name")
        if name is not None and not isinstance(name, str):
            raise ParseError(self.path, self.lines.get((key, "name")),
                             f"name must be a string, not {name!r}", token="name")
        try:
            return ConvertOptions.make(options, **merged), name
        except UsageError as e:
            bad = next((k for k in merged if f"<<{k}>>" in e.template), None)
            line = self.lines.get((where.get(bad), bad)) if bad else None
            raise ParseError(self.path, line, f"{_message(e)} (for {rel})",
                             token=bad) from None

    def unused(self) -> list:
        """[(table, line)] of tables that named no take or folder of the library."""
        return [(t, self.lines.get((t, None))) for t in sorted(self.tables)
                if t not in self.used]


def _message(error: UsageError) -> str:
    # the file speaks its own keys: 'meters-per-unit', not the parameter's name
    return re.sub(r"<<(\w+)(?:=[^<>]*)?>>", lambda m: m.group(1).replace("_", "-"),
                  error.template)


def _toml():
    if sys.version_info >= (3, 11):
        import tomllib
        return tomllib
    import tomli                                          # the same parser, before 3.11
    return tomli


def _unquote(token: str) -> str:
    if token[:1] in "\"'":
        import json
        return json.loads(token) if token[0] == '"' else token[1:-1]
    return token


def read_settings(path) -> TakeSettings:
    """Read a settings file (see the module docstring). ParseError with the file and line
    for TOML it cannot parse, an unknown key, a value of the wrong type, a name outside a
    take's table, and a table nested inside another."""
    path = Path(path)
    raw = path.read_bytes()
    text = decode_text(raw) if not isinstance(raw, str) else raw
    toml = _toml()
    try:
        data = toml.loads(text)
    except toml.TOMLDecodeError as e:
        line = getattr(e, "lineno", None)
        if line is None:
            m = re.search(r"line (\d+)", str(e))
            line = int(m.group(1)) if m else None
        why = re.sub(r"\s*\(at line \d+, column \d+\)", "", str(e)) if line else str(e)
        raise ParseError(path, line, f"not valid TOML: {why}") from None
    # each table's and key's line, by a scan of the text (the TOML parser keeps none)
    lines, table = {}, None
    for n, line_text in enumerate(text.splitlines(), 1):
        m = _HEADER.match(line_text)
        if m:
            table = _unquote(m.group(1)).replace("\\", "/").strip("/").lower()
            lines.setdefault((table, None), n)
            continue
        m = _KEY.match(line_text)
        if m and table is not None:
            lines.setdefault((table, _unquote(m.group(1)).replace("-", "_")), n)
    settings = TakeSettings(path=path, lines=lines)
    for name, values in data.items():
        table = name.replace("\\", "/").strip("/").lower()
        if not isinstance(values, dict):
            raise ParseError(path, _first_line(text, name),
                             f"{name!r} is a value outside any table; put it under "
                             f"[defaults] or a folder's or take's table", token=name)
        out = {}
        for key, value in values.items():
            option = key.replace("-", "_")
            line = lines.get((table, option))
            if isinstance(value, dict):
                raise ParseError(path, lines.get((f"{table}.{key}".lower(), None)) or line,
                                 f"table [{name}.{key}] is nested in [{name}]; name the "
                                 f"folder or take with '/' in one table name, "
                                 f"[\"{name}/{key}\"]", token=key)
            if option not in KEYS:
                from difflib import get_close_matches
                near = get_close_matches(option, KEYS, n=1)
                hint = f" (did you mean {near[0].replace('_', '-')}?)" if near else ""
                raise ParseError(path, line, f"unknown setting {key!r} in [{name}]{hint}; "
                                 f"settings: {', '.join(k.replace('_', '-') for k in KEYS)}",
                                 token=key)
            if option == "name" and table == "defaults":
                raise ParseError(path, line, "a name belongs to one take's table, not to "
                                 "[defaults]", token=key)
            if option in ("up_axis", "units", "missing", "gaps", "joint_orient",
                          "proxy_purpose") and isinstance(value, str):
                # choices in any case, as on the command line ("z" is Z)
                value = value.upper() if option == "up_axis" else value.lower()
            out[option] = value
        if table == "defaults":
            settings.defaults = out
        else:
            settings.tables[table] = out
    return settings


def _first_line(text: str, key: str):
    for n, line_text in enumerate(text.splitlines(), 1):
        if re.match(r"\s*" + re.escape(key) + r"\s*=", line_text):
            return n
    return None
