"""The architecture's rules, checked on the source (docs/architecture.md, "Rules")."""

from __future__ import annotations

import ast
import importlib
import pkgutil
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
#: package -> its folder (the parts at the top level, the root package's own rooms)
PACKAGES = {"urdf": ROOT / "urdf", "twin": ROOT / "twin", "rl": ROOT / "rl", "identify": ROOT / "identify",
            "bridge": ROOT / "bridge", "workflows": ROOT / "armtwin" / "workflows",
            "view": ROOT / "armtwin" / "view", "cli": ROOT / "armtwin" / "cli"}
ROOT_MODULES = [ROOT / "armtwin" / f for f in ("__init__.py", "__main__.py", "errors.py", "io.py", "values.py",
                                                "text.py")]


def _modules():
    for pkg, folder in PACKAGES.items():
        for path in sorted(folder.rglob("*.py")):
            yield pkg, path
    for path in ROOT_MODULES:
        yield "armtwin", path


def _tree(path: Path) -> ast.Module:
    return ast.parse(path.read_text(), str(path))


def test_the_parts_are_linked_in_by_relative_symlinks():
    for name in ("urdf", "twin", "rl", "identify", "bridge"):
        link = ROOT / "armtwin" / name
        assert link.is_symlink() and str(link.readlink()) == f"../{name}"


def test_only_the_twin_imports_pybullet():
    offenders = []
    for pkg, path in _modules():
        if pkg == "twin":
            continue
        for node in ast.walk(_tree(path)):
            if isinstance(node, ast.Import):
                names = [a.name for a in node.names]
            elif isinstance(node, ast.ImportFrom):
                names = [node.module or ""] + [a.name for a in node.names]
            else:
                continue
            if any(n.split(".")[0] == "pybullet" or n.endswith("_bullet") or n == "pb" for n in names):
                offenders.append(f"{path.relative_to(ROOT)}:{node.lineno}")
    assert not offenders, f"PyBullet imported outside twin/: {offenders}"


def _private_definitions(pkg_paths) -> set[str]:
    out = set()
    for path in pkg_paths:
        for node in ast.walk(_tree(path)):
            if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef, ast.ClassDef)) and node.name.startswith("_"):
                out.add(node.name)
            elif isinstance(node, ast.Attribute) and isinstance(node.ctx, ast.Store) and node.attr.startswith("_"):
                out.add(node.attr)
            elif isinstance(node, ast.Name) and isinstance(node.ctx, ast.Store) and node.id.startswith("_"):
                out.add(node.id)
    return {n for n in out if not (n.startswith("__") and n.endswith("__"))}


def test_no_private_names_across_packages():
    by_pkg: dict[str, list[Path]] = {}
    for pkg, path in _modules():
        by_pkg.setdefault(pkg, []).append(path)
    defined = {pkg: _private_definitions(paths) for pkg, paths in by_pkg.items()}
    offenders = []
    for pkg, paths in by_pkg.items():
        foreign = set().union(*(d for p, d in defined.items() if p != pkg)) - defined[pkg]
        for path in paths:
            for node in ast.walk(_tree(path)):
                if isinstance(node, ast.ImportFrom) and (node.module or "").startswith("armtwin."):
                    parts = (node.module or "").split(".")
                    target = parts[1] if len(parts) > 1 else "armtwin"
                    if target != pkg and (any(p.startswith("_") for p in parts[2:])
                                          or any(a.name.startswith("_") for a in node.names)):
                        offenders.append(f"{path.relative_to(ROOT)}:{node.lineno} imports a private name of {target}")
                if isinstance(node, ast.Attribute) and node.attr in foreign and not (
                        isinstance(node.value, ast.Name) and node.value.id in ("self", "cls")):
                    offenders.append(f"{path.relative_to(ROOT)}:{node.lineno} uses .{node.attr} of another package")
    assert not offenders, offenders


@pytest.mark.parametrize("package", ["armtwin", "armtwin.urdf", "armtwin.twin", "armtwin.rl", "armtwin.identify",
                                     "armtwin.bridge", "armtwin.view", "armtwin.workflows"])
def test_package_exports_are_not_shadowed_by_submodules(package):
    """A name in ``__all__`` is never also a submodule (``bridge.mirror`` the function once lost to
    ``bridge.mirror`` the module), and every exported name resolves."""
    mod = importlib.import_module(package)
    subs = {m.name for m in pkgutil.iter_modules(mod.__path__)}
    exported = set(getattr(mod, "__all__", ()))
    assert not exported & subs, f"{package} exports names of its submodules: {sorted(exported & subs)}"
    for name in exported:
        getattr(mod, name)


def test_modules_hold_one_idea():
    """Module sizes stay reviewable; the table builder is orchestration only."""
    assert len((ROOT / "rl" / "table.py").read_text().splitlines()) <= 300
    long = [(str(p.relative_to(ROOT)), n) for _, p in _modules()
            if (n := len(p.read_text().splitlines())) > 600]
    assert not long, long


def test_no_family_names_outside_the_family_modules():
    """A third family needs no edits elsewhere: nothing branches on "rrr" / "rrp"."""
    offenders = []
    for pkg, path in _modules():
        if path.parent.name == "families" or pkg == "cli":
            continue
        for node in ast.walk(_tree(path)):
            if isinstance(node, ast.Compare) and any(isinstance(c, ast.Constant) and c.value in ("rrr", "rrp")
                                                     for c in node.comparators):
                offenders.append(f"{path.relative_to(ROOT)}:{node.lineno}")
    assert not offenders, offenders


def test_light_entry_points_do_not_start_heavy_libraries():
    """``armtwin --help``, ``import armtwin`` (it registers the Gymnasium ids) and scene parsing
    stay light: no PyBullet, sympy or scipy (benchmarks/bench_import.py prints the times)."""
    import subprocess
    import sys

    code = ("import sys, contextlib, io\n"
            "import armtwin, armtwin.twin.scene\n"
            "armtwin.twin.scene.load_scene('default', family='rrp')\n"
            "from armtwin.cli import build_parser\n"
            "with contextlib.redirect_stdout(io.StringIO()):\n"
            "    try:\n"
            "        build_parser().parse_args(['--help'])\n"
            "    except SystemExit:\n"
            "        pass\n"
            "import gymnasium\n"
            "assert 'armtwin/Reach-v0' in gymnasium.registry\n"
            "print(sorted(m for m in ('pybullet', 'sympy', 'scipy', 'viser', 'hebi', 'dask', 'distributed')\n"
            "             if m in sys.modules))\n")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip() == "[]"


def test_importing_identify_loads_no_heavy_library():
    """``import armtwin.identify`` (and reading measurements) once cost 5-14 s, mostly yourdfpy that
    only a URDF rewrite needs: sympy, scipy, yourdfpy, trimesh and PyBullet load where used."""
    import subprocess
    import sys

    code = ("import sys\n"
            "import armtwin.identify\n"
            "from armtwin.identify import read_measurements, rewrite_urdf\n"
            "print(sorted(m for m in ('pybullet', 'sympy', 'scipy', 'yourdfpy', 'trimesh', 'lxml') if m in sys.modules))\n"
            "from armtwin.identify import identify\n"
            "print(callable(identify), 'scipy' in sys.modules)\n")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert out.returncode == 0, out.stderr
    assert out.stdout.split("\n")[:2] == ["[]", "True True"]


def test_dask_is_imported_only_inside_functions():
    """The optional extra ``armtwin[cluster]`` (dask, distributed) loads where a cluster is used,
    never at a module's top level (``import armtwin.rl.uncertainty`` works without it)."""
    offenders = []
    for _, path in _modules():
        tree = _tree(path)
        inside = {id(n) for f in ast.walk(tree) if isinstance(f, (ast.FunctionDef, ast.AsyncFunctionDef))
                  for n in ast.walk(f)}
        for node in ast.walk(tree):
            if isinstance(node, ast.Import):
                names = [a.name for a in node.names]
            elif isinstance(node, ast.ImportFrom):
                names = [node.module or ""]
            else:
                continue
            if any(n.split(".")[0] in ("dask", "distributed") for n in names) and id(node) not in inside:
                offenders.append(f"{path.relative_to(ROOT)}:{node.lineno}")
    assert not offenders, f"dask imported at module level: {offenders}"


def _pyright_config() -> dict:
    import tomllib

    return tomllib.loads((ROOT / "pyproject.toml").read_text())["tool"]["pyright"]


def _checked_files() -> list[Path]:
    """The .py files basedpyright's include/exclude select, as pyright walks them: it does not
    descend into symlinked folders, so a file reached only through a link is never checked."""
    import fnmatch

    cfg = _pyright_config()
    exclude = [p.rstrip("/") for p in cfg.get("exclude", [])]

    def excluded(rel: str) -> bool:
        return any(fnmatch.fnmatch(rel, pat) or rel == pat or rel.startswith(pat + "/") or
                   fnmatch.fnmatch(rel, pat + "/*") for pat in exclude)

    out = []
    for inc in cfg["include"]:
        for path in sorted((ROOT / inc).rglob("*.py")):
            rel = path.relative_to(ROOT)
            linked = any((ROOT / Path(*rel.parts[:i])).is_symlink() for i in range(1, len(rel.parts)))
            if not linked and not excluded(rel.as_posix()):
                out.append(path)
    return out


def test_every_python_file_is_type_checked_exactly_once():
    """Every .py file of the repository (the firmware's host tests aside) is in basedpyright's
    selection once by its real path: the five parts by their own folders, never through
    ``armtwin/<part>`` links (which pyright would skip, or a second include would check twice)."""
    checked = [p.resolve() for p in _checked_files()]
    assert len(checked) == len(set(checked)), "a file is selected twice"
    every = {p.resolve() for p in ROOT.rglob("*.py")
             if ".git" not in p.parts and "firmware" not in p.parts and "build" not in p.parts
             and not any(part.startswith(".") for part in p.relative_to(ROOT).parts)}
    missing = sorted(str(p.relative_to(ROOT)) for p in every - set(checked))
    assert not missing, f"never type-checked: {missing}"


#: where "three joints" may be written down: the robot families, the fast bounds engines (three
#: joints by design; rl.table.fast_fill_applies dispatches around them), the Makeblock board and
#: its emulator (three servos), and the spatial kernels (x, y, z and 3 x 3 matrices)
THREE_JOINT_MODULES = ("urdf/families/", "rl/fill_rotational.py", "rl/fill_generic.py", "rl/bounded.py",
                       "rl/motion.py", "rl/pairs.py", "rl/field.py", "rl/prune.py", "twin/geometry.py",
                       "twin/distance.py", "twin/clearance.py", "twin/rounding.py", "bridge/makeblock.py",
                       "bridge/emulator.py", "urdf/fk_kernels.py", "twin/camera.py")
_XYZ_METAVAR = ("X", "Y", "Z")


def _joint_count_literals(path: Path) -> list[str]:
    import re

    text = path.read_text()
    lines = text.splitlines()
    out = []
    for node in ast.walk(ast.parse(text, str(path))):
        if isinstance(node, ast.Call):
            fn = node.func
            name = fn.id if isinstance(fn, ast.Name) else fn.attr if isinstance(fn, ast.Attribute) else ""
            line = lines[node.lineno - 1]
            if name == "range" and len(node.args) == 1 and isinstance(node.args[0], ast.Constant) \
                    and node.args[0].value == 3 and "# xyz" not in line:
                out.append(f"{node.lineno}: range(3)")
            kw = {k.arg: k.value for k in node.keywords}
            nargs = kw.get("nargs")
            if isinstance(nargs, ast.Constant) and nargs.value == 3:
                meta = kw.get("metavar")
                names = tuple(e.value for e in meta.elts if isinstance(e, ast.Constant)) \
                    if isinstance(meta, ast.Tuple) else ()
                if names != _XYZ_METAVAR:
                    out.append(f"{node.lineno}: nargs=3 for something other than X Y Z")
        if isinstance(node, ast.Constant) and isinstance(node.value, str):
            v = node.value
            if v in ("q1", "q2", "q3") or re.search(r"\bq1[, ]+q2[, ]+q3\b", v):
                out.append(f"{node.lineno}: the joint names q1..q3 ({v[:40]!r})")
    for k, line in enumerate(lines, 1):
        if re.search(r"\((S|N|n), 6\)", line):
            out.append(f"{k}: a (S, 6) shape")
    return out


def test_no_joint_count_literals_outside_the_family_modules():
    """Sizes follow from the robot model (issue 20): no ``range(3)`` over joints, ``(S, 6)``
    moves, ``nargs=3`` joint states or ``q1..q3`` columns outside the modules that are about
    three joints by design (``# xyz`` marks a loop over coordinates)."""
    offenders = []
    for _, path in _modules():
        rel = path.relative_to(ROOT).as_posix()
        if any(rel.startswith(m) for m in THREE_JOINT_MODULES):
            continue
        offenders += [f"{rel}:{hit}" for hit in _joint_count_literals(path)]
    assert not offenders, offenders


def test_the_joint_count_check_finds_what_it_bans(tmp_path):
    bad = tmp_path / "bad.py"
    bad.write_text('import argparse\nfor j in range(3):\n    pass\nCOLS = ("q1", "q2", "q3")\n'
                   'p = argparse.ArgumentParser()\np.add_argument("--start", nargs=3)\n'
                   'p.add_argument("--goal", nargs=3, metavar=("X", "Y", "Z"))\n"""moves (S, 6)"""\n'
                   'for k in range(3):  # xyz\n    pass\n')
    hits = _joint_count_literals(bad)
    assert sorted(int(h.split(":")[0]) for h in hits) == [2, 4, 4, 4, 6, 8], hits


def test_every_slow_entry_names_a_test():
    """``tests/conftest.py``'s SLOW_TESTS (tests marked slow in one place) name existing tests."""
    tree = _tree(ROOT / "tests" / "conftest.py")
    [SLOW_TESTS] = [ast.literal_eval(n.value) for n in tree.body if isinstance(n, ast.Assign)
                    and any(isinstance(t, ast.Name) and t.id == "SLOW_TESTS" for t in n.targets)]
    assert SLOW_TESTS
    missing = []
    for entry in SLOW_TESTS:
        file, name = entry.split("::")
        defined = {n.name for n in ast.walk(_tree(ROOT / "tests" / file)) if isinstance(n, ast.FunctionDef)}
        if name not in defined:
            missing.append(entry)
    assert not missing, f"SLOW_TESTS names tests that no longer exist: {missing}"
