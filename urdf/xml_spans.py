"""Where elements and attribute values sit in an XML document's text, for edits that leave every
other byte as it was (a URDF rewritten by a parser loses comments, order and formatting).

:func:`start_tags` lists the start (and empty-element) tags outside comments, CDATA and
processing instructions, each with its element path (``("robot", "joint", "origin")``), its
attributes and their character spans; :func:`splice` replaces spans. Only well-formed documents
are edited: the caller parses the text with a real parser first.
"""

from __future__ import annotations

import html
import re
from dataclasses import dataclass, field
from typing import Iterable
from xml.sax.saxutils import escape

from armtwin.errors import ArmtwinError

__all__ = ["Attr", "StartTag", "attr_value_text", "splice", "start_tags"]

_NAME = r"[^\s/>!?=\"']+"
_TAG = re.compile(rf"<(/?)({_NAME})((?:\s+{_NAME}\s*=\s*(?:\"[^\"]*\"|'[^']*'))*)\s*(/?)>")
_ATTR = re.compile(rf"({_NAME})\s*=\s*(\"([^\"]*)\"|'([^']*)')")
_SKIP = (("<!--", "-->"), ("<![CDATA[", "]]>"), ("<?", "?>"))


@dataclass(frozen=True)
class Attr:
    """An attribute: its unescaped ``value``, the span ``start:end`` of the raw value (inside the
    quotes) and the quote character."""

    value: str
    start: int
    end: int
    quote: str


@dataclass(frozen=True)
class StartTag:
    """A start or empty-element tag: element ``path`` from the document element down to this one,
    the ancestors' tags (``parents``, outermost first), its ``attrs``, and its span ``start:end``."""

    path: tuple[str, ...]
    start: int
    end: int
    attrs: dict[str, Attr] = field(default_factory=dict)
    parents: tuple["StartTag", ...] = ()
    empty: bool = False

    @property
    def name(self) -> str:
        return self.path[-1]


def _skip_to(text: str, i: int) -> int | None:
    """The index after a comment, CDATA section, processing instruction or declaration at ``i``."""
    for opener, closer in _SKIP:
        if text.startswith(opener, i):
            end = text.find(closer, i + len(opener))
            return len(text) if end < 0 else end + len(closer)
    if text.startswith("<!", i):                      # <!DOCTYPE ...> (with an internal subset [...])
        depth, j = 0, i + 2
        while j < len(text):
            c = text[j]
            if c == "[":
                depth += 1
            elif c == "]":
                depth -= 1
            elif c == ">" and depth <= 0:
                return j + 1
            j += 1
        return len(text)
    return None


def start_tags(text: str) -> list[StartTag]:
    """Every start tag of ``text`` in document order (module docstring)."""
    out: list[StartTag] = []
    stack: list[StartTag] = []
    i = 0
    while True:
        i = text.find("<", i)
        if i < 0:
            return out
        skip = _skip_to(text, i)
        if skip is not None:
            i = skip
            continue
        m = _TAG.match(text, i)
        if m is None:
            raise ArmtwinError(f"cannot read the XML tag at character {i}; expected a well-formed document")
        closing, name, attrs_text, empty = m.group(1), m.group(2), m.group(3), m.group(4)
        if closing:
            if not stack or stack[-1].name != name:
                raise ArmtwinError(f"unbalanced XML end tag </{name}> at character {i}")
            stack.pop()
        else:
            attrs: dict[str, Attr] = {}
            base = m.start(3)
            for a in _ATTR.finditer(attrs_text):
                quote = a.group(2)[0]
                group = 3 if quote == '"' else 4
                raw = a.group(group)
                attrs[a.group(1)] = Attr(html.unescape(raw), base + a.start(group), base + a.end(group), quote)
            path = tuple(t.name for t in stack) + (name,)
            tag = StartTag(path, m.start(), m.end(), attrs, tuple(stack), bool(empty))
            out.append(tag)
            if not empty:
                stack.append(tag)
        i = m.end()


def attr_value_text(value: str, quote: str = '"') -> str:
    """``value`` escaped for an attribute quoted with ``quote``."""
    return escape(value, {'"': "&quot;"} if quote == '"' else {"'": "&apos;"})


def splice(text: str, edits: Iterable[tuple[int, int, str]]) -> str:
    """``text`` with each span ``start:end`` replaced by its string (spans must not overlap)."""
    out, pos = [], 0
    for start, end, new in sorted(edits):
        if start < pos:
            raise ArmtwinError("overlapping edits of one XML document")
        out += [text[pos:start], new]
        pos = end
    out.append(text[pos:])
    return "".join(out)
