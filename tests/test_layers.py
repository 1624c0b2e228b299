"""The package layers: every import in the packages, at module top or inside a function, goes from
a higher layer to a lower one (or stays inside its own package), and the command line starts
without loading the numerical stack.

Layers (docs/conventions.md, "Layers"): ``ins_sim.core`` (0) < ``ins_sim.sensors``,
``ins_sim.strapdown``, ``trajectories`` (1, independent of each other) < ``compensation`` (2) <
``ins_sim.app`` (3).
"""

from __future__ import annotations

import ast
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
LAYERS = {
    "ins_sim.core": 0,
    "ins_sim.sensors": 1,
    "ins_sim.strapdown": 1,
    "trajectories": 1,
    "compensation": 2,
    "ins_sim.app": 3,
}
#: The one module whose imports are deferred into functions: each command loads what it needs,
#: so that ``ins-sim --help`` does not load numba, gtsam or scipy.
LAZY_MODULES = {"ins_sim.app.cli"}
#: Third-party packages imported inside functions elsewhere, each only on the path that needs it
#: (Dask: only with ``--scheduler``).
LAZY_THIRD_PARTY = {"distributed"}


def _package(module: str) -> str | None:
    """The layer key of a dotted module name (None for modules outside the project)."""
    for key in sorted(LAYERS, key=len, reverse=True):
        if module == key or module.startswith(key + "."):
            return key
    return None


def _modules() -> list[tuple[str, Path]]:
    out = []
    for top in ("ins_sim", "compensation", "trajectories"):
        for p in sorted((ROOT / top).rglob("*.py")):
            parts = p.relative_to(ROOT).with_suffix("").parts
            name = ".".join(parts[:-1] if parts[-1] == "__init__" else parts)
            out.append((name, p))
    return out


def _imports(name: str, path: Path) -> list[tuple[str, int, bool]]:
    """``(imported module, line, inside a function)`` for every import statement of a module."""
    tree = ast.parse(path.read_text(), str(path))
    is_pkg = path.name == "__init__.py"
    found = []

    def visit(node: ast.AST, in_function: bool) -> None:
        for child in ast.iter_child_nodes(node):
            nested = in_function or isinstance(child, (ast.FunctionDef, ast.AsyncFunctionDef, ast.Lambda))
            if isinstance(child, ast.Import):
                found.extend((a.name, child.lineno, in_function) for a in child.names)
            elif isinstance(child, ast.ImportFrom):
                if child.level:  # relative: resolve against this module's package
                    base = name.split(".") if is_pkg else name.split(".")[:-1]
                    base = base[: len(base) - (child.level - 1)]
                    mod = ".".join(base + ([child.module] if child.module else []))
                else:
                    mod = child.module or ""
                found.append((mod, child.lineno, in_function))
                # `from pkg import submodule` imports the submodule too
                found.extend((f"{mod}.{a.name}", child.lineno, in_function) for a in child.names)
            visit(child, nested)

    visit(tree, False)
    return found


MODULES = _modules()


def test_every_module_has_a_layer():
    missing = [n for n, _ in MODULES if _package(n) is None and n != "ins_sim"]
    assert not missing, f"modules outside every layer: {missing}"


@pytest.mark.parametrize("name,path", MODULES, ids=[n for n, _ in MODULES])
def test_imports_go_down_the_layers(name, path):
    own = _package(name)
    bad = []
    for mod, line, _ in _imports(name, path):
        other = _package(mod)
        if other is None or own is None or other == own:
            continue
        if LAYERS[other] >= LAYERS[own]:
            bad.append(
                f"{path.relative_to(ROOT)}:{line} imports {mod} (layer {LAYERS[other]} from layer {LAYERS[own]})"
            )
    assert not bad, "\n".join(bad)


@pytest.mark.parametrize("name,path", MODULES, ids=[n for n, _ in MODULES])
def test_imports_are_at_module_top_except_in_the_cli(name, path):
    if name in LAZY_MODULES:
        return
    lazy = sorted(
        {
            f"{path.relative_to(ROOT)}:{line} imports {mod.split('.')[0]} inside a function"
            for mod, line, inside in _imports(name, path)
            if inside and mod.split(".")[0] not in LAZY_THIRD_PARTY
        }
    )
    assert not lazy, "\n".join(lazy)


def test_the_layer_check_sees_a_violation(tmp_path):
    """The checks above can fail: a lower layer importing a higher one, and a lazy import."""
    p = tmp_path / "probe.py"
    p.write_text("import numpy\n\ndef f():\n    from compensation import ekf\n")
    found = _imports("ins_sim.core.probe", p)
    assert ("compensation", 4, True) in found
    assert LAYERS[_package("compensation")] > LAYERS[_package("ins_sim.core.probe")]


def test_cli_help_does_not_load_the_numerical_stack():
    code = (
        "import sys, ins_sim.app.cli as c\n"
        "c.build_parser()\n"
        "heavy = ('numba', 'gtsam', 'scipy', 'matplotlib', 'filterpy', 'distributed', 'compensation',"
        " 'trajectories')\n"
        "print(sorted({m.split('.')[0] for m in sys.modules} & set(heavy)))\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True, cwd=ROOT)
    assert out.stdout.strip() == "[]", out.stdout + out.stderr
