"""Text from users on its way to a terminal or a spreadsheet.

A robot, scene or obstacle name, a file path, a device's reply or a Dask worker's message may hold
control characters: ``ESC]0;...BEL`` retitles a terminal, ``ESC[2J`` clears it, a carriage return
or a newline forges an output line, a bidirectional override reorders what is shown. They are
shown escaped (``\\x1b``, ``\\n``, ``\\u202e``), never raw:

- :func:`shown`: one user string inside a line of output (every control and format character
  escaped, the newline and the tab too);
- :func:`terminal_safe`: whole output text (what the command line writes to stdout and stderr
  goes through it): control characters escaped but the line breaks and tabs the output itself
  is made of (and, for stderr, the carriage return of a status line);
- :func:`csv_text`: a text cell of a CSV file a spreadsheet may open: a cell starting with ``=``,
  ``+``, ``-``, ``@`` (or a tab or carriage return) would be a formula there, so it gets a leading
  apostrophe, and its control characters are escaped.
"""

from __future__ import annotations

import re

__all__ = ["csv_text", "shown", "terminal_safe"]

#: what makes a spreadsheet read a cell as a formula
FORMULA_STARTS = ("=", "+", "-", "@", "\t", "\r")
_NAMED = {"\n": "\\n", "\r": "\\r", "\t": "\\t"}


def _escape(c: str) -> str:
    o = ord(c)
    return _NAMED.get(c) or (f"\\x{o:02x}" if o < 0x100 else f"\\u{o:04x}" if o < 0x10000 else f"\\U{o:08x}")


def shown(text) -> str:
    """``text`` (anything; ``str()`` of it) with every character that is not printable escaped
    (controls, format characters such as bidirectional overrides, separators, unassigned code
    points): safe inside one line of a terminal's output."""
    s = str(text)
    if s.isprintable():
        return s
    return "".join(c if c.isprintable() else _escape(c) for c in s)


def terminal_safe(text: str, keep: str = "\n\t") -> str:
    """Output text with every character that is not printable escaped, but for those in ``keep``
    (the line breaks and tabs the output is made of)."""
    if all(part.isprintable() for part in re.split(f"[{re.escape(keep)}]", text)):
        return text
    return "".join(c if c.isprintable() or c in keep else _escape(c) for c in text)


def csv_text(cell) -> str:
    """A text cell for a CSV file: control characters escaped, and a leading apostrophe when a
    spreadsheet would take it for a formula (``=``, ``+``, ``-``, ``@``, tab, carriage return)."""
    s = str(cell)
    guarded = "'" + s if s.startswith(FORMULA_STARTS) else s
    return shown(guarded)
