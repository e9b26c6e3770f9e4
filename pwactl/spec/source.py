"""Reading a spec file and finding the line where a TOML key is written.

:class:`SpecSource` holds the text, the parsed document and a map from key
paths (``"phases.approach.target"``) to 1-based line numbers, built by a
small line scanner (tomllib keeps no positions).  The scanner understands
table headers, arrays of tables, dotted and quoted keys and the keys of
one-line inline tables; for anything else :meth:`SpecSource.line` falls
back to the nearest enclosing key it knows.
"""

from __future__ import annotations

import hashlib
import re
import tomllib
from pathlib import Path

from pwactl.errors import SpecError

__all__ = ["SpecSource", "split_key"]

_HEADER = re.compile(r"^\s*(\[\[?)\s*(.*?)\s*\]\]?\s*(#.*)?$")
_KEYPART = r'(?:[A-Za-z0-9_+-]+|"(?:[^"\\]|\\.)*"|\'[^\']*\')'
_KEYLINE = re.compile(r"^\s*(" + _KEYPART + r"(?:\s*\.\s*" + _KEYPART + r")*)\s*=")
_INLINE_KEY = re.compile(r"[{,]\s*(" + _KEYPART + r")\s*=")
_INDEX = re.compile(r"\[(\d+)\]")


def _bracket_delta(text):
    """Opening minus closing brackets/braces in ``text``, strings and comments ignored."""
    text = re.sub(r'"(?:[^"\\]|\\.)*"|\'[^\']*\'', "", text).split("#", 1)[0]
    return text.count("[") + text.count("{") - text.count("]") - text.count("}")


def split_key(dotted):
    """Split a TOML dotted key (``a."b.c".d``) into its parts, unquoted."""
    parts = re.findall(_KEYPART, dotted)
    return [p[1:-1] if p[:1] in "\"'" else p for p in parts]


class SpecSource:
    """A spec file's bytes, text, parsed TOML and key -> line map.

    Parameters
    ----------
    path : str or pathlib.Path

    Raises
    ------
    SpecError
        When the file cannot be read, is not UTF-8 or not valid TOML (with the
        line tomllib reports).
    """

    def __init__(self, path):
        self.path = str(path)
        try:
            raw = Path(path).read_bytes()
        except OSError as exc:
            raise SpecError(self.path, "", f"cannot read the spec: {exc.strerror or exc}") from None
        self.hash = hashlib.sha256(raw).hexdigest()
        try:
            self.text = raw.decode("utf-8")
        except UnicodeDecodeError as exc:
            raise SpecError(self.path, "", f"not UTF-8 text ({exc.reason} at byte {exc.start})") \
                from None
        try:
            self.data = tomllib.loads(self.text)
        except tomllib.TOMLDecodeError as exc:
            msg = str(exc)
            m = re.search(r"\(at line (\d+), column \d+\)", msg)
            line = int(m.group(1)) if m else None
            raise SpecError(self.path, "", f"TOML syntax error: {msg}", line) from None
        self.lines = self.text.splitlines()
        self._map = self._scan()

    # -- key -> line ----------------------------------------------------------------
    def _scan(self):
        found = {}
        table = []
        aot_count = {}
        depth = 0  # open brackets/braces of a multi-line value
        for no, line in enumerate(self.lines, start=1):
            stripped = line.strip()
            if not stripped or stripped.startswith("#"):
                continue
            if depth > 0:
                depth += _bracket_delta(line)
                continue
            h = _HEADER.match(line)
            if h and not _KEYLINE.match(line):
                parts = split_key(h.group(2))
                if h.group(1) == "[[":
                    base = ".".join(parts)
                    k = aot_count.get(base, 0)
                    aot_count[base] = k + 1
                    parts = parts[:-1] + [f"{parts[-1]}[{k}]"]
                table = parts
                for k in range(1, len(table) + 1):  # [a.b] also locates a
                    found.setdefault(".".join(table[:k]), no)
                continue
            m = _KEYLINE.match(line)
            if not m:
                continue
            key = table + split_key(m.group(1))
            found.setdefault(".".join(key), no)
            rest = line[m.end():]
            depth = max(0, _bracket_delta(rest))
            if "{" in rest:  # keys of a one-line inline table (nested ones flattened)
                for km in _INLINE_KEY.finditer(rest):
                    found.setdefault(".".join(key + split_key(km.group(1))), no)
        return found

    def line(self, key, hint=None):
        """Best-known line of ``key`` (e.g. ``"modes.bl.A[1][2]"``), or None.

        Parameters
        ----------
        key : str
            Key path; list indices in brackets.
        hint : str, optional
            A string value expected at that key (e.g. an inequality); when
            given, the first line at or after the key's line that contains it
            quoted is returned.
        """
        base = _INDEX.sub("", key)
        parts = base.split(".") if base else []
        no = None
        while parts:
            no = self._map.get(".".join(parts))
            if no is not None:
                break
            parts.pop()
        if no is not None and hint:
            for k in range(no - 1, len(self.lines)):
                if k > no - 1 and _HEADER.match(self.lines[k]) \
                        and not _KEYLINE.match(self.lines[k]):
                    break  # the hint must sit in the key's own table
                if f'"{hint}"' in self.lines[k] or f"'{hint}'" in self.lines[k]:
                    return k + 1
        return no

    def error(self, key, message, hint=None):
        """A :class:`SpecError` for ``key`` with the line filled in when known."""
        return SpecError(self.path, key, message, self.line(key, hint))
