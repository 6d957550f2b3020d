"""Layers import downward only (README, "Layout"): a static check of every import in the package."""

import ast
from pathlib import Path

import tacbench

LAYERS = ["sim", "sensors", "tasks", "envs", "data", "training", "policies", "rl", "worldmodels", "evaluation", "cli"]
# Top-level helper modules: importable from every layer; they may import only the layers listed.
HELPERS = {"_io": [], "_deps": [], "_checks": [], "_cliargs": [], "_protocol": [], "_torch": [], "video": ["_deps"],
           "jobs": ["_deps"]}
ROOT = Path(tacbench.__file__).parent


def _imports(path: Path) -> list[tuple[int, str]]:
    out = []
    for node in ast.walk(ast.parse(path.read_text(), str(path))):
        if isinstance(node, ast.Import):
            out += [(node.lineno, a.name) for a in node.names]
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            out.append((node.lineno, node.module))
    return [(n, m) for n, m in out if m == "tacbench" or m.startswith("tacbench.")]


def _unit(module: str) -> str:
    parts = module.split(".")
    return parts[1] if len(parts) > 1 else ""


def test_every_import_goes_down_the_layers():
    bad = []
    for path in sorted(ROOT.rglob("*.py")):
        rel = path.relative_to(ROOT)
        own = rel.parts[0] if len(rel.parts) > 1 else rel.stem
        if own in ("__init__", "__main__"):  # the package's front doors may name anything
            continue
        for line, module in _imports(path):
            target = _unit(module)
            if target in ("", own) or target in HELPERS and own not in HELPERS:
                continue
            if own in HELPERS:
                ok = target in HELPERS[own]
            elif target in HELPERS:
                ok = True
            else:
                ok = target in LAYERS and LAYERS.index(target) < LAYERS.index(own)
            if not ok:
                bad.append(f"{rel}:{line} ({own}) imports {module}")
    assert not bad, "imports against the layer order:\n" + "\n".join(bad)


def test_every_package_folder_has_a_layer():
    folders = {p.name for p in ROOT.iterdir() if p.is_dir() and (p / "__init__.py").exists()}
    modules = {p.stem for p in ROOT.glob("*.py")} - {"__init__", "__main__"}
    assert folders <= set(LAYERS), folders - set(LAYERS)
    assert modules <= set(HELPERS), modules - set(HELPERS)
