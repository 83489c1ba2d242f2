"""The floor plan (bayes_ves._layout) holds: every module is in a layer, and every import of a module of
bayes_ves - at the top or inside a function - goes to its own layer or one it may import."""

import ast
from pathlib import Path

import pytest

from bayes_ves._layout import LAYERS, LAZY_HOOKS, layer_of

PACKAGE = Path(__file__).resolve().parents[1] / "bayes_ves"


def _modules():
    for path in sorted(PACKAGE.rglob("*.py")):
        rel = path.relative_to(PACKAGE.parent).with_suffix("")
        parts = list(rel.parts)
        if parts[-1] == "__init__":
            parts = parts[:-1]
        yield ".".join(parts), path


def _imports(name: str, path: Path):
    """(imported module, line) of every import of bayes_ves in the module ``name``."""
    tree = ast.parse(path.read_text(encoding="utf-8"))
    is_pkg = path.name == "__init__.py"
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            for a in node.names:
                if a.name.split(".")[0] == "bayes_ves":
                    yield a.name, node.lineno
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = name.split(".") if is_pkg else name.split(".")[:-1]
                base = base[:len(base) - node.level + 1]
                mod = ".".join(base + ([node.module] if node.module else []))
            else:
                mod = node.module or ""
            if mod.split(".")[0] != "bayes_ves":
                continue
            if mod == "bayes_ves":            # from bayes_ves import plots: the module named
                for a in node.names:
                    yield f"bayes_ves.{a.name}", node.lineno
            else:
                yield mod, node.lineno


MODULES = dict(_modules())


def test_every_module_is_in_a_layer():
    missing = []
    for name in MODULES:
        try:
            layer_of(name)
        except ValueError as e:
            missing.append(str(e))
    assert not missing, missing
    names = [m for layer in LAYERS for m in layer.members]
    assert len(names) == len(set(names)), "a member placed in two layers"
    below = set()
    for layer in LAYERS:                      # a layer imports only layers below it
        assert set(layer.may_import) <= below, (layer.name, set(layer.may_import) - below)
        below.add(layer.name)


@pytest.mark.parametrize("name", sorted(MODULES))
def test_imports_follow_the_floor_plan(name):
    here = layer_of(name)
    bad = []
    for target, line in _imports(name, MODULES[name]):
        try:
            there = layer_of(target)
        except ValueError:
            there = layer_of(target.rsplit(".", 1)[0])   # from bayes_ves.x import name: the module x
        if there.name == here.name or there.name in here.may_import:
            continue
        if (name, target) in LAZY_HOOKS:
            continue
        bad.append(f"line {line}: {target} ({there.name}) from the {here.name} layer, which may import "
                   f"{', '.join(here.may_import) or 'nothing of bayes_ves'}")
    assert not bad, f"{name}: " + "; ".join(bad)
