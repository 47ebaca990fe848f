"""TOML with a line index: where each dotted key of a document is written.

Key paths are dotted, with array elements indexed: ``plant.lead_m_per_rev``, ``runs[2].delay_ms``.
A key that is not a bare TOML key (letters, digits, ``_``, ``-``) is written quoted: ``a."b.c"``.
"""

from __future__ import annotations

import json
import re
import tomllib
from bisect import bisect_right
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from needlebot.core.errors import UserError
from needlebot.core.tomldepth import MAX_DEPTH, too_deep

_BARE_KEY = re.compile(r"[A-Za-z0-9_-]+\Z")
_BARE_KEY_PREFIX = re.compile(r"[A-Za-z0-9_-]+")


class ConfigError(UserError):
    """A malformed experiment file or settings dict.

    Attributes:
        source: the file (or ``"<dict>"``) the data came from.
        key: the dotted key path the problem is at ("" for the whole document).
        line: its 1-based line in ``source``, or None when unknown.
    """

    def __init__(self, source: str, key: str, line: int | None, message: str) -> None:
        self.source = source
        self.key = key
        self.line = line
        self.detail = message
        where = f"{source}:{line}" if line is not None else source
        super().__init__(f"{where}: {message}")


# --------------------------------------------------------------------------------------------
# Key paths
# --------------------------------------------------------------------------------------------


def _format_key(key: str) -> str:
    return key if _BARE_KEY.match(key) else json.dumps(key, ensure_ascii=False)


def key_path(prefix: str, key: str | int) -> str:
    """Extend the dotted key path ``prefix`` by a table key (str) or an array index (int)."""
    if isinstance(key, int):
        return f"{prefix}[{key}]"
    seg = _format_key(key)
    return f"{prefix}.{seg}" if prefix else seg


def _parent_path(path: str) -> str | None:
    """``a.b[2].c`` -> ``a.b[2]`` -> ``a.b`` -> ``a`` -> ``""`` -> None (quoted keys respected)."""
    if not path:
        return None
    if path.endswith("]"):
        return path[: path.rindex("[")]
    in_quote = False
    cut = 0
    i = 0
    while i < len(path):
        c = path[i]
        if in_quote:
            if c == "\\":
                i += 1
            elif c == '"':
                in_quote = False
        elif c == '"':
            in_quote = True
        elif c == ".":
            cut = i
        i += 1
    return path[:cut]


# --------------------------------------------------------------------------------------------
# TOML loading with a line index
# --------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class TomlDocument:
    """A parsed TOML file.

    Attributes:
        path: the file name as given (used in error messages).
        data: the document as tomllib parses it.
        lines: dotted key path -> 1-based line where the key (or table header, or array
            element) appears.
    """

    path: str
    data: dict[str, Any]
    lines: dict[str, int]

    def line(self, key: str) -> int | None:
        """Line of ``key``, or of its nearest ancestor that has one, or None."""
        return lookup_line(self.lines, key)


def lookup_line(lines: Mapping[str, int] | None, key: str) -> int | None:
    if not lines:
        return None
    path: str | None = key
    while path is not None:
        if path in lines:
            return lines[path]
        path = _parent_path(path)
    return None


#: Largest experiment or tuning file (bytes): a real one is a few kB.
MAX_FILE_BYTES = 1 << 20


def load_toml(path: str | Path) -> TomlDocument:
    """Read and parse a TOML file, indexing the line of every key.

    Raises:
        ConfigError: the file is missing, unreadable or not valid TOML (message names the line).
    """
    source = str(path)
    try:
        size = Path(path).stat().st_size
        if size > MAX_FILE_BYTES:
            limit = f"{MAX_FILE_BYTES // 2**20} MiB (a real one is a few kB)"
            message = f"the file is {size / 2**20:.1f} MiB; a definition is at most {limit}"
            raise ConfigError(source, "", None, message)
        text = Path(path).read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as exc:
        raise ConfigError(source, "", None, f"cannot read file: {exc}") from exc
    try:
        data = tomllib.loads(text)
        deep = too_deep(data)
        if deep is not None:
            message = f"{deep}: arrays or tables nested deeper than {MAX_DEPTH} levels"
            raise ConfigError(source, deep, None, message)
        lines = index_lines(text)
    except tomllib.TOMLDecodeError as exc:
        m = re.search(r"\(at line (\d+), column \d+\)", str(exc))
        line = int(m.group(1)) if m else None
        raise ConfigError(source, "", line, f"invalid TOML: {exc}") from exc
    except RecursionError:
        line = next(
            (i for i, t in enumerate(text.splitlines(), 1) if t.count("[") > MAX_DEPTH), None
        )
        raise ConfigError(
            source, "", line, f"arrays or tables nested deeper than {MAX_DEPTH} levels"
        ) from None
    return TomlDocument(path=source, data=data, lines=lines)


def index_lines(text: str) -> dict[str, int]:
    """Map dotted key paths of a *valid* TOML text to their 1-based line numbers.

    Covers table headers, arrays of tables (``runs[2]``), ``key = value`` lines, dotted and
    quoted keys, and keys inside inline tables and arrays (each on the line it is written).
    Best effort: a construct the scanner does not understand ends the index early instead of
    failing the load.
    """
    scanner = _LineScanner(text)
    try:
        scanner.document()
    except (_ScanError, IndexError, ValueError):
        pass
    return scanner.lines


class _ScanError(Exception):
    pass


class _LineScanner:
    """A structure-only TOML scanner: it skips values and records where keys are."""

    _SCALAR_END = frozenset(",]}\n#")

    def __init__(self, text: str) -> None:
        self.text = text
        self.n = len(text)
        self.pos = 0
        self.lines: dict[str, int] = {}
        self._line_starts = [0] + [m.end() for m in re.finditer("\n", text)]
        self._aot_count: dict[str, int] = {}

    # -- helpers
    def line_at(self, pos: int) -> int:
        return bisect_right(self._line_starts, pos)

    def peek(self, k: int = 0) -> str:
        i = self.pos + k
        return self.text[i] if i < self.n else ""

    def skip_ws(self, newlines: bool = False) -> None:
        """Skip blanks (and newlines and comments when ``newlines``)."""
        while self.pos < self.n:
            c = self.text[self.pos]
            if c in " \t\r":
                self.pos += 1
            elif c == "#" and newlines:
                self.skip_comment()
            elif c == "\n" and newlines:
                self.pos += 1
            else:
                return

    def skip_comment(self) -> None:
        end = self.text.find("\n", self.pos)
        self.pos = self.n if end < 0 else end

    def record(self, path: str, pos: int, *, overwrite: bool = True) -> None:
        if overwrite or path not in self.lines:
            self.lines[path] = self.line_at(pos)

    # -- grammar
    def document(self) -> None:
        prefix = ""
        while True:
            self.skip_ws(newlines=True)
            if self.pos >= self.n:
                return
            start = self.pos
            if self.text.startswith("[[", self.pos):
                self.pos += 2
                keys = self.key()
                self.skip_ws()
                if not self.text.startswith("]]", self.pos):
                    raise _ScanError("expected ]]")
                self.pos += 2
                prefix = self.header(keys, start, array=True)
            elif self.peek() == "[":
                self.pos += 1
                keys = self.key()
                self.skip_ws()
                if self.peek() != "]":
                    raise _ScanError("expected ]")
                self.pos += 1
                prefix = self.header(keys, start, array=False)
            else:
                self.keyval(prefix)
            self.skip_ws()
            if self.peek() == "#":
                self.skip_comment()

    def header(self, keys: list[str], pos: int, *, array: bool) -> str:
        path = ""
        for seg in keys[:-1]:
            path = key_path(path, seg)
            self.record(path, pos, overwrite=False)
            if path in self._aot_count:
                path = key_path(path, self._aot_count[path] - 1)
        path = key_path(path, keys[-1])
        if array:
            self.record(path, pos, overwrite=False)
            index = self._aot_count.get(path, 0)
            self._aot_count[path] = index + 1
            path = key_path(path, index)
        self.record(path, pos)
        return path

    def keyval(self, prefix: str) -> None:
        start = self.pos
        keys = self.key()
        path = prefix
        for seg in keys[:-1]:
            path = key_path(path, seg)
            self.record(path, start, overwrite=False)
        path = key_path(path, keys[-1])
        self.record(path, start)
        self.skip_ws()
        if self.peek() != "=":
            raise _ScanError("expected =")
        self.pos += 1
        self.skip_ws()
        self.value(path)

    def key(self) -> list[str]:
        """A (possibly dotted, possibly quoted) key; the position ends after it."""
        parts: list[str] = []
        while True:
            self.skip_ws()
            c = self.peek()
            if c == '"':
                raw = self.basic_string()
                try:
                    parts.append(json.loads(raw))
                except ValueError:  # a TOML-only escape such as \e: keep the text
                    parts.append(raw[1:-1])
            elif c == "'":
                end = self.text.index("'", self.pos + 1)
                parts.append(self.text[self.pos + 1 : end])
                self.pos = end + 1
            else:
                m = _BARE_KEY_PREFIX.match(self.text, self.pos)
                if not m:
                    raise _ScanError("expected a key")
                parts.append(m.group(0))
                self.pos = m.end()
            self.skip_ws()
            if self.peek() == ".":
                self.pos += 1
                continue
            return parts

    def basic_string(self) -> str:
        """Skip a one-line basic string starting at pos; return its text with the quotes."""
        i = self.pos + 1
        while True:
            c = self.text[i]
            if c == "\\":
                i += 2
            elif c == '"':
                break
            elif c == "\n":
                raise _ScanError("unterminated string")
            else:
                i += 1
        raw = self.text[self.pos : i + 1]
        self.pos = i + 1
        return raw

    def multiline_string(self, quote: str) -> None:
        i = self.pos + 3
        while True:
            c = self.text[i]
            if c == "\\" and quote == '"':
                i += 2
            elif self.text.startswith(quote * 3, i):
                i += 3
                # up to two quotes may directly precede the closing delimiter
                extra = 0
                while extra < 2 and i < self.n and self.text[i] == quote:
                    i += 1
                    extra += 1
                break
            else:
                i += 1
        self.pos = i

    def value(self, path: str) -> None:
        c = self.peek()
        if self.text.startswith('"""', self.pos):
            self.multiline_string('"')
        elif self.text.startswith("'''", self.pos):
            self.multiline_string("'")
        elif c == '"':
            self.basic_string()
        elif c == "'":
            self.pos = self.text.index("'", self.pos + 1) + 1
        elif c == "[":
            self.array(path)
        elif c == "{":
            self.inline_table(path)
        else:
            while self.pos < self.n and self.text[self.pos] not in self._SCALAR_END:
                self.pos += 1

    def array(self, path: str) -> None:
        self.pos += 1
        index = 0
        while True:
            self.skip_ws(newlines=True)
            if self.peek() == "]":
                self.pos += 1
                return
            element = key_path(path, index)
            self.record(element, self.pos)
            self.value(element)
            self.skip_ws(newlines=True)
            if self.peek() == ",":
                self.pos += 1
                index += 1
            elif self.peek() != "]":
                raise _ScanError("expected , or ]")

    def inline_table(self, path: str) -> None:
        self.pos += 1
        while True:
            # TOML 1.0 keeps inline tables on one line; newlines tolerated (TOML 1.1 allows them)
            self.skip_ws(newlines=True)
            if self.peek() == "}":
                self.pos += 1
                return
            self.keyval(path)
            self.skip_ws(newlines=True)
            if self.peek() == ",":
                self.pos += 1
            elif self.peek() != "}":
                raise _ScanError("expected , or }")
