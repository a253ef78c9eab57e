"""Every shell command in README.md and docs/*.md runs as written.

Commands live in fenced ```bash blocks (synopses in ```text blocks, which are not run). Each
document's bash blocks run in order, as bash scripts (``set -e``), in one fresh folder per
document, with ``armtwin``, ``python`` and ``pytest`` on PATH meaning this checkout. Only the
commands listed in SKIP are left out — each needs hardware, a person at a browser, or installs
software — and every entry of SKIP must still occur in the documents.
"""

from __future__ import annotations

import os
import re
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
DOCS = [ROOT / "README.md", *sorted((ROOT / "docs").glob("*.md"))]

HARDWARE, BROWSER, INSTALL = "needs a real arm", "serves the view until Ctrl-C (a person at a browser)", \
    "installs software (network, changes this environment)"
SKIP = {
    # README.md: the quick start (its pieces between '&&')
    "python3 -m venv .venv || { apt-get update": INSTALL,
    "apt-get install -y python3-venv": INSTALL,
    "python3 -m venv .venv; }": INSTALL,
    "python3 -m venv .venv": INSTALL,
    ". .venv/bin/activate": "the virtual environment of the quick start (this suite runs in its own)",
    "pip install .": INSTALL,
    "apt-get update": INSTALL,
    "apt-get install -y liburdfdom-tools chromium g++ python3-venv": INSTALL,
    "pip install -e '.[test]' --config-settings editable_mode=compat": INSTALL,
    "pytest": "the whole test suite (this test is part of it)",
    "python examples/twin_from_python.py --robot makeblock-rrp": "runs from the repository root (tests/test_examples.py "
                                                                 "runs it)",
    "pip install 'armtwin[rl]'": INSTALL,
    "python examples/sb3_reach.py": "trains for minutes with stable-baselines3 (tests/test_examples.py runs it on a "
                                    "tiny budget)",
    'pytest -m "not slow"': "the test suite again (this test is part of it)",
    "basedpyright": "the type check that CI runs right before this suite (.ci/run)",
    "armtwin view hebi-rrr --policy reach.npz": BROWSER,
    "armtwin mirror hebi-rrr --backend hebi --family Arm --names J1,J2,J3 --log run.csv --view": HARDWARE,
    "armtwin mirror makeblock-rrp --backend makeblock --port /dev/ttyUSB0 --log run.jsonl": HARDWARE,
    "armtwin measure hebi-rrr --backend hebi --family Arm --names J1,J2,J3 --poses poses.csv --tcp prompt -o arm.csv":
        HARDWARE,
    "armtwin execute reach.npz --backend hebi --family Arm --names J1,J2,J3": HARDWARE,
    "armtwin pick-place hebi-rrr --pick 0.3 -0.1 0.1 --place 0.15 0.3 0.15 --backend hebi --family Arm "
    "--names J1,J2,J3 --gripper-port /dev/ttyACM0": HARDWARE,
    # docs/bridge.md
    "armtwin mirror hebi-rrr --backend hebi --family Arm --names J1_base,J2_shoulder,J3_elbow --view": HARDWARE,
    "armtwin measure makeblock-rrp --backend makeblock --port /dev/ttyUSB0 --poses poses.csv --tcp prompt -o arm.csv":
        HARDWARE,
    "armtwin pick-place makeblock-rrp --pick 0.17 0.05 -0.09 --place 0.08 0.12 -0.07 --backend makeblock "
    "--port /dev/ttyUSB0 --gripper-port /dev/ttyUSB1": HARDWARE,
    # docs/view.md
    "pip install 'armtwin[view]'": INSTALL,
    "armtwin view hebi-rrr": BROWSER,
    "armtwin view makeblock-rrp --scene none --start 0.3 -0.5 -0.02": BROWSER,
    "armtwin view hebi-rrr --set l3=0.27 --scene none": BROWSER,
    "armtwin mirror hebi-rrr --backend hebi --view": HARDWARE,
}


def bash_blocks(text: str) -> list[str]:
    """The contents of the fenced ```bash blocks of a markdown text."""
    return re.findall(r"^```bash\n(.*?)^```", text, flags=re.S | re.M)


def _strip_comment(line: str) -> str:
    return re.sub(r"(^|\s)#.*$", "", line).strip()


def commands(block: str) -> list[str]:
    """The commands of a block: each line without its comment, split at ``&&``."""
    out = []
    for line in block.splitlines():
        out += [c.strip() for c in _strip_comment(line).split("&&") if c.strip()]
    return out


def runnable(block: str) -> str:
    """The block as a script with the SKIP commands left out."""
    lines = []
    for line in block.splitlines():
        keep = [c.strip() for c in _strip_comment(line).split("&&") if c.strip() and c.strip() not in SKIP]
        if keep:
            lines.append(" && ".join(keep))
    return "\n".join(lines)


def _tools(folder: Path) -> dict:
    """PATH and environment: armtwin, python and pytest of this checkout."""
    folder.mkdir()
    py = sys.executable
    scripts = {
        "armtwin": f'#!/bin/sh\nexec "{py}" -m armtwin "$@"\n',
        "python": f'#!/bin/sh\nexec "{py}" "$@"\n',
        "pytest": f'#!/bin/sh\ncd "{ROOT}" && exec "{py}" -m pytest -q -p no:cacheprovider "$@"\n',
    }
    for name, text in scripts.items():
        (folder / name).write_text(text)
        (folder / name).chmod(0o755)
    env = dict(os.environ)
    env["PATH"] = f"{folder}{os.pathsep}{env.get('PATH', '')}"
    env["PYTHONPATH"] = os.pathsep.join([str(ROOT), env.get("PYTHONPATH", "")]).rstrip(os.pathsep)
    return env


def test_the_readme_fk_figure_is_what_fk_prints(capsys):
    from armtwin.cli import main

    assert main(["fk", "hebi-rrr", "1.06", "0.59", "-0.88"]) == 0
    twin_row = [ln for ln in capsys.readouterr().out.splitlines() if ln.startswith("twin")][0].split()[1:]
    readme = (ROOT / "README.md").read_text(encoding="utf-8")
    assert f"prints TCP ({', '.join(twin_row)}) m" in " ".join(readme.split())


def test_commands_are_in_bash_blocks_and_every_skip_is_still_documented():
    documented, indented = set(), []
    for doc in DOCS:
        text = doc.read_text(encoding="utf-8")
        for block in bash_blocks(text):
            documented.update(commands(block))
        outside = re.sub(r"^```.*?^```", "", text, flags=re.S | re.M)
        indented += [f"{doc.name}: {ln.strip()}" for ln in outside.splitlines() if re.match(r"^ {4}(armtwin|pytest|pip) ", ln)]
    assert not indented, f"commands outside ```bash blocks: {indented}"
    stale = sorted(set(SKIP) - documented)
    assert not stale, f"SKIP lists commands the documents no longer show: {stale}"
    assert len(documented) > 40


def test_ci_runs_the_readme_test_command_as_written():
    """``.ci/run`` runs exactly the README's quick-start command 2 (the one line after its comment)."""
    readme = bash_blocks((ROOT / "README.md").read_text(encoding="utf-8"))[0].splitlines()
    command_2 = readme[[k for k, ln in enumerate(readme) if ln.startswith("# 2.")][0] + 1]
    ci = [ln for ln in (ROOT / ".ci" / "run").read_text().splitlines() if ln.strip() and not ln.startswith(("#", " "))]
    assert ci[-1] == command_2
    assert "python3 -m venv .venv" in command_2 and ". .venv/bin/activate" in command_2


RUNNABLE = [d for d in DOCS if any(runnable(b) for b in bash_blocks(d.read_text(encoding="utf-8")))]


def test_the_documents_with_commands():
    """The pages that show commands are all run below (kinematics.md shows formulas only)."""
    assert {d.name for d in RUNNABLE} >= {"README.md", "bridge.md", "identify.md", "planning.md", "view.md"}


@pytest.mark.slow
@pytest.mark.parametrize("doc", RUNNABLE, ids=lambda p: p.name)
def test_every_documented_command_runs_as_written(doc, tmp_path):
    blocks = bash_blocks(doc.read_text(encoding="utf-8"))
    scripts = [runnable(b) for b in blocks]
    env = _tools(tmp_path / "bin")
    work = tmp_path / "work"
    work.mkdir()
    for k, (block, script) in enumerate(zip(blocks, scripts)):
        if not script:
            continue
        code, out, err = _run_block(script, work, env, tmp_path / f"block{k}")
        assert code == 0, (f"{doc.name}: this block failed (exit {code}):\n{block}\n"
                           f"--- stdout\n{out[-3000:]}\n--- stderr\n{err[-3000:]}")
        assert "Traceback" not in err, err[-3000:]


def _run_block(script, cwd, env, stem, timeout=300):
    """Run a block as a bash script in its own process group (output to files, so a background
    job it leaves behind cannot hold a pipe open); the group is ended afterwards."""
    import signal

    out_path, err_path = stem.with_suffix(".out"), stem.with_suffix(".err")
    with open(out_path, "w") as out, open(err_path, "w") as err:
        proc = subprocess.Popen(["bash", "-c", "set -eo pipefail\n" + script], cwd=cwd, env=env, stdout=out,
                                stderr=err, start_new_session=True)
        try:
            code = proc.wait(timeout=timeout)
        except subprocess.TimeoutExpired:
            code = -1
        finally:
            try:
                os.killpg(proc.pid, signal.SIGTERM)
            except ProcessLookupError:
                pass
            proc.wait()
    return code, out_path.read_text(), err_path.read_text()
