"""User text in the live view: shown as text, never run as markup.

viser renders its GUI text as Markdown with raw HTML enabled, so an obstacle named
``<iframe srcdoc=...>`` would become an iframe in the operator's browser, and ``![x](http://...)``
would load a picture from anywhere. Every string the view takes from a user file, a caller or an
exception goes through :func:`md_text` before it reaches a Markdown element: each ASCII
punctuation character is backslash-escaped (CommonMark shows it literally: no tag, link, image,
emphasis or table), an invisible word joiner (U+2060) goes before every ``.``, ``:`` and ``@``
(GitHub Markdown turns ``www.x``, ``http://x`` and ``a@b.c`` into links after unescaping: the
joiner breaks those patterns, not the text), and line breaks, other control characters and format
characters (bidi overrides, zero-width marks) become visible escapes, so one line stays one line
and reads as what it is.
"""

from __future__ import annotations

import string
import unicodedata

_PUNCTUATION = frozenset(string.punctuation)
#: before these, a word joiner: no autolink (www., scheme:, user@host) can form across it
_LINKING = frozenset(".:@")
_JOINER = "\u2060"


def _visible(ch: str) -> str:
    """A control, format (bidi overrides, zero-width) or line/paragraph separator character as a
    visible escape; any other character as itself."""
    if unicodedata.category(ch) in ("Cc", "Cf", "Zl", "Zp"):
        code = ord(ch)
        return f"\\x{code:02x}" if code < 0x100 else (f"\\u{code:04x}" if code < 0x10000 else f"\\U{code:08x}")
    return ch


def md_text(text) -> str:
    """``text`` (any object, shown by ``str``) as Markdown that displays exactly that text."""
    shown = "".join(_visible(ch) for ch in str(text))
    return "".join((_JOINER if ch in _LINKING else "") + ("\\" + ch if ch in _PUNCTUATION else ch) for ch in shown)


def plain_text(text) -> str:
    """``text`` for a plain-text element (a label): control characters as visible escapes."""
    return "".join(_visible(ch) for ch in str(text))
