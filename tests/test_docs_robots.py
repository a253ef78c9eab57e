"""docs/robots.md's Python examples run as written (its bash blocks run in test_docs_commands)."""

from __future__ import annotations

import contextlib
import io
import re
from pathlib import Path

import pytest

DOC = Path(__file__).resolve().parents[1] / "docs" / "robots.md"
BLOCKS = re.findall(r"^```python\n(.*?)^```", DOC.read_text(), flags=re.S | re.M)


def test_the_page_has_examples():
    assert len(BLOCKS) >= 3


@pytest.mark.parametrize("index", range(len(BLOCKS)))
def test_python_example_runs(index, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    out = io.StringIO()
    with contextlib.redirect_stdout(out):
        exec(compile(BLOCKS[index], f"docs/robots.md python block {index + 1}", "exec"), {})
    if "identify_chain" in BLOCKS[index]:
        text = out.getvalue()
        assert "lbr_iiwa_joint_7.offset: held, it does not move the TCP position" in text
        assert "nonlinear:" in text and "residual RMS" in text
        worst = re.search(r"worst TCP error: nominal ([\d.]+) mm, calibrated ([\d.]+) mm", text)
        assert worst is not None and float(worst.group(1)) > 2.0 and float(worst.group(2)) < 0.5
