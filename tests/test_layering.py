"""Imports point one way: between packages, and between the sub-layers inside them.

Everything imports as `crosshand.<package>`; a bare `import sim` anywhere in the repository would
load a second copy of the modules, so it is refused too. `import crosshand.sim` stays light.
"""
from __future__ import annotations

import ast
import subprocess
import sys
from pathlib import Path

from crosshand.core.paths import REPO_ROOT

FOLDERS = {"core": REPO_ROOT / "crosshand" / "core", "robots": REPO_ROOT / "robots",
           "sim": REPO_ROOT / "sim", "learn": REPO_ROOT / "learn", "plan": REPO_ROOT / "plan",
           "real": REPO_ROOT / "real", "diagnose": REPO_ROOT / "diagnose",
           "pipeline": REPO_ROOT / "crosshand" / "pipeline"}
# Which of our packages each package may import. The CLI (crosshand.cli, crosshand.commands) sits
# on top and may import everything.
ALLOWED = {
    "core": set(),
    "robots": {"core"},
    "sim": {"core", "robots"},
    "learn": {"core", "robots", "sim"},
    "plan": {"core", "robots", "sim", "learn"},
    "real": {"core", "robots", "sim", "learn", "plan"},
    "diagnose": {"core", "robots", "sim", "learn", "plan"},
    "pipeline": {"core", "robots", "sim", "learn", "plan", "diagnose"},   # the demo's steps, below the CLI
}
# Sub-layers: a sub-package (or top module) may import only those of a lower rank, and itself.
SUBLAYERS = {
    "sim": [{"backend"}, {"field_tree"}, {"params", "sdf", "render", "observe"}, {"materials", "effects"}, {"mpm"},
            {"scene", "coupling"}, {"envs"}, {"generate"}],
    "learn": [{"losses"}, {"model"}, {"data", "checkpoint"}, {"evaluate"}, {"train"}, {"sweep"}],
}
BARE = {"sim", "learn", "robots", "plan", "real", "diagnose"}


def _imports(path: Path) -> list[str]:
    """Absolute module names imported by a file, skipping `if TYPE_CHECKING:` blocks."""
    tree = ast.parse(path.read_text(), filename=str(path))
    skip = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.If) and "TYPE_CHECKING" in ast.unparse(node.test):
            skip.update(id(n) for b in node.body for n in ast.walk(b))
    names = []
    for node in ast.walk(tree):
        if id(node) in skip:
            continue
        if isinstance(node, ast.Import):
            names += [a.name for a in node.names]
        elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
            names.append(node.module)
            names += [f"{node.module}.{a.name}" for a in node.names]  # `from crosshand.sim import mpm`
    return names


def _package_of(module: str) -> tuple[str, str] | None:
    """('sim', 'mpm') for crosshand.sim.mpm.solver; None for modules not ours (or the CLI)."""
    parts = module.split(".")
    if parts[0] != "crosshand" or len(parts) < 2:
        return None
    return (parts[1], parts[2] if len(parts) > 2 else "")


def _rank(pkg: str, sub: str) -> int | None:
    for i, layer in enumerate(SUBLAYERS.get(pkg, [])):
        if sub in layer:
            return i
    return None


def _violations(pkg: str, path: Path) -> list[str]:
    rel = path.relative_to(FOLDERS[pkg])
    own_sub = rel.parts[0].removesuffix(".py") if len(rel.parts) else ""
    bad, seen = [], set()
    for mod in _imports(path):
        if mod.split(".")[0] in BARE:
            bad.append(f"bare import {mod} (import crosshand.{mod})")
            continue
        target = _package_of(mod)
        if target is None:
            continue
        dep, sub = target
        if (dep, sub) in seen:  # `from crosshand.sim.envs import base` names the same target twice
            continue
        seen.add((dep, sub))
        if dep not in FOLDERS:  # the CLI, or the root package itself
            if dep in ("cli", "commands"):
                bad.append(f"imports the CLI ({mod})")
            continue
        if dep != pkg:
            if dep not in ALLOWED[pkg]:
                bad.append(f"imports {mod} ({pkg} may import {sorted(ALLOWED[pkg])})")
            continue
        mine, theirs = _rank(pkg, own_sub), _rank(pkg, sub)
        if mine is not None and theirs is not None and sub != own_sub and theirs >= mine:
            bad.append(f"imports {mod}: {pkg}.{sub} is not below {pkg}.{own_sub}")
    return bad


def test_every_sub_package_has_a_layer():
    for pkg, layers in SUBLAYERS.items():
        known = set().union(*layers)
        present = {p.name for p in FOLDERS[pkg].iterdir() if (p / "__init__.py").exists()}
        present |= {p.stem for p in FOLDERS[pkg].glob("*.py") if p.stem != "__init__"}
        assert present <= known, f"{pkg}: give these a layer in SUBLAYERS: {sorted(present - known)}"


def test_imports_point_one_way():
    bad = []
    for pkg, folder in FOLDERS.items():
        for f in folder.rglob("*.py"):
            bad += [f"{f.relative_to(REPO_ROOT)}: {v}" for v in _violations(pkg, f)]
    assert not bad, "layering violations:\n" + "\n".join(bad)


def test_no_bare_imports_in_tests_bench_or_cli():
    bad = []
    for folder in (REPO_ROOT / "tests", REPO_ROOT / "bench", REPO_ROOT / "crosshand"):
        for f in folder.rglob("*.py"):
            bad += [f"{f.relative_to(REPO_ROOT)}: {m}" for m in _imports(f) if m.split(".")[0] in BARE]
    assert not bad, "bare imports (use crosshand.<package>):\n" + "\n".join(bad)


def test_import_sim_is_light():
    code = ("import sys, crosshand.sim, crosshand.sim.backend, crosshand.core.config, crosshand.core.registry;"
            "heavy = [m for m in ('taichi', 'sapien', 'torch', 'warp', 'ray') if m in sys.modules];"
            "print(','.join(heavy))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=REPO_ROOT.parent,
                         check=True)
    assert out.stdout.strip() == "", f"import crosshand.sim pulled in: {out.stdout.strip()}"


def test_packages_import_only_under_the_root():
    """Outside the checkout, `import sim` fails and `import crosshand.sim` works."""
    code = ("import importlib.util as u, crosshand.sim, crosshand.robots, crosshand.core.io;"
            "print([n for n in ('sim', 'robots', 'learn', 'plan', 'real', 'diagnose') if u.find_spec(n)])")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=REPO_ROOT.parent,
                         check=True)
    assert out.stdout.strip() == "[]", f"top-level names installed: {out.stdout.strip()}"


def test_layering_check_catches_violations(tmp_path):
    sim_dir = tmp_path / "sim" / "mpm"
    sim_dir.mkdir(parents=True)
    f = sim_dir / "x.py"
    f.write_text("import crosshand.learn.model\nfrom crosshand.sim.envs import base\nimport sim.io\n"
                 "from typing import TYPE_CHECKING\nif TYPE_CHECKING:\n    from crosshand.sim.generate import x\n")
    saved = FOLDERS["sim"]
    FOLDERS["sim"] = tmp_path / "sim"
    try:
        bad = _violations("sim", f)
    finally:
        FOLDERS["sim"] = saved
    assert len(bad) == 3, bad
    assert any("bare import sim.io" in b for b in bad)
    assert any("crosshand.learn.model" in b for b in bad)
    assert any("sim.envs is not below sim.mpm" in b for b in bad)
