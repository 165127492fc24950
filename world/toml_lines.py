"""Line numbers of TOML keys, found by scanning the text (tomllib gives none for semantic errors).

`key_lines(text)` maps key paths such as ("arena", "width_mm") or ("timeline", 2, "speed") to the
1-based line where the key (or the table header) is written; `line_of(lines, path)` falls back to
the nearest enclosing table when a key is implicit (a default, an inline-table member).
"""

from __future__ import annotations

import re

Path = tuple[str | int, ...]

_BARE = re.compile(r"[A-Za-z0-9_-]+")


def _split_key(text: str) -> list[str]:
    """Split a (possibly dotted, possibly quoted) TOML key into its parts."""
    parts: list[str] = []
    i, n = 0, len(text)
    while i < n:
        ch = text[i]
        if ch in " \t.":
            i += 1
        elif ch in "\"'":
            end = text.find(ch, i + 1)
            end = n if end < 0 else end
            parts.append(text[i + 1 : end])
            i = end + 1
        else:
            m = _BARE.match(text, i)
            if not m:
                break
            parts.append(m.group(0))
            i = m.end()
    return parts


def _key_end(line: str) -> int:
    """Index of the '=' that ends the key part of a key/value line, or -1."""
    quote = ""
    for i, ch in enumerate(line):
        if quote:
            if ch == quote:
                quote = ""
        elif ch in "\"'":
            quote = ch
        elif ch == "=":
            return i
    return -1


def _open_brackets(value: str) -> int:
    """Net count of '[' and '{' outside strings and comments in a value fragment."""
    return _brackets(value)[0]


def _brackets(value: str, depth: int = 0) -> tuple[int, int]:
    """Depth after a value fragment that starts at `depth`, and the deepest point within it."""
    deepest, quote, i = depth, "", 0
    while i < len(value):
        ch = value[i]
        if quote:
            if ch == "\\" and quote == '"':
                i += 1
            elif ch == quote:
                quote = ""
        elif ch in "\"'":
            quote = ch
        elif ch == "#":
            break
        elif ch in "[{":
            depth += 1
            deepest = max(deepest, depth)
        elif ch in "]}":
            depth -= 1
        i += 1
    return depth, deepest


def line_deeper_than(text: str, limit: int) -> int | None:
    """First line where arrays or inline tables nest more than `limit` deep (None: nowhere).

    Scans without parsing, so a value nested thousands deep is found before tomllib recurses.
    """
    skip_until: str | None = None
    depth = 0
    for number, raw in enumerate(text.splitlines(), start=1):
        if skip_until is not None:
            if skip_until in raw:
                skip_until = None
            continue
        line = raw.strip()
        if depth == 0:
            if not line or line.startswith("#") or line.startswith("["):
                continue  # blank, comment or table header
            eq = _key_end(line)
            if eq < 0:
                continue
            line = line[eq + 1 :].strip()
            for triple in ('"""', "'''"):
                if line.startswith(triple) and line.count(triple) == 1:
                    skip_until = triple
            if skip_until is not None:
                continue
        depth, deepest = _brackets(line, depth)
        depth = max(depth, 0)
        if deepest > limit:
            return number
    return None


def key_lines(text: str) -> dict[Path, int]:
    """Map every table header and key path in `text` to its 1-based line number."""
    lines: dict[Path, int] = {}
    counts: dict[Path, int] = {}
    table: Path = ()
    skip_until: str | None = None  # closing triple quote of a multi-line string
    depth = 0  # open brackets of a multi-line array
    for number, raw in enumerate(text.splitlines(), start=1):
        if skip_until is not None:
            if skip_until in raw:
                skip_until = None
            continue
        if depth > 0:
            depth += _open_brackets(raw)
            continue
        line = raw.strip()
        if not line or line.startswith("#"):
            continue
        if line.startswith("[[") or line.startswith("["):
            is_array = line.startswith("[[")
            inner = line[2 : line.find("]]")] if is_array else line[1 : line.find("]")]
            table = _resolve(_split_key(inner), counts, is_array)
            for end in range(1, len(table) + 1):  # the tables (and array) a header implies
                lines.setdefault(table[:end], number)
            continue
        eq = _key_end(line)
        if eq < 0:
            continue
        path = table + tuple(_split_key(line[:eq]))
        for end in range(len(table) + 1, len(path) + 1):  # a dotted key implies its tables
            lines.setdefault(path[:end], number)
        value = line[eq + 1 :].strip()
        for triple in ('"""', "'''"):
            if value.startswith(triple) and value.count(triple) == 1:
                skip_until = triple
        if skip_until is None:
            depth = _open_brackets(value)
    return lines


def _resolve(names: list[str], counts: dict[Path, int], is_array: bool) -> Path:
    """Turn a header's names into an indexed path, counting arrays of tables."""
    path: Path = ()
    for depth, name in enumerate(names):
        path = path + (name,)
        last = depth == len(names) - 1
        if last and is_array:
            index = counts.get(path, -1) + 1
            counts[path] = index
            # a new element resets the counters of arrays nested below it
            for key in [k for k in counts if len(k) > len(path) and k[: len(path)] == path]:
                del counts[key]
            path = path + (index,)
        elif path in counts:
            path = path + (counts[path],)
    return path


def line_of(lines: dict[Path, int], path: Path) -> int | None:
    """Line of `path`, or of its nearest enclosing key or table; None if nothing matches."""
    for end in range(len(path), 0, -1):
        found = lines.get(path[:end])
        if found is not None:
            return found
    return None
