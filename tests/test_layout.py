"""The layout's rules, checked on the source: imports across the four packages point down the
layers and use public names only (import-linter checks the modules in ``make lint``; this checks
the names, which it cannot see)."""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = ("shearband", "agents", "shear_env", "core")  # top to bottom


def _private(name: str) -> bool:
    return name.startswith("_") and not (name.startswith("__") and name.endswith("__"))


def cross_package_imports(path: Path) -> list[tuple[int, str, str]]:
    """``(line, module, name)`` of each absolute import of another of the packages (``name`` is
    ``""`` for ``import pkg.mod``)."""
    own = path.relative_to(ROOT).parts[0]
    out = []
    for node in ast.walk(ast.parse(path.read_text(), str(path))):
        if isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
            if node.module.split(".")[0] in PACKAGES and node.module.split(".")[0] != own:
                out += [(node.lineno, node.module, a.name) for a in node.names]
        elif isinstance(node, ast.Import):
            for a in node.names:
                if a.name.split(".")[0] in PACKAGES and a.name.split(".")[0] != own:
                    out.append((node.lineno, a.name, ""))
    return out


def _foreign_names(tree: ast.AST, own: str) -> dict[str, str]:
    """The local names that the imports bind to a module or object of another of the packages,
    with what they stand for: ``import core.kernels`` binds ``core`` (``"core"``), ``import
    core.kernels as K`` ``K`` (``"core.kernels"``), ``from shear_env import reference as R``
    ``R`` (``"shear_env.reference"``)."""
    names = {}
    for node in ast.walk(tree):
        if isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
            if node.module.split(".")[0] in PACKAGES and node.module.split(".")[0] != own:
                for a in node.names:
                    names[a.asname or a.name] = f"{node.module}.{a.name}"
        elif isinstance(node, ast.Import):
            for a in node.names:
                top = a.name.split(".")[0]
                if top in PACKAGES and top != own:
                    names[a.asname or top] = a.name if a.asname else top
    return names


def private_attribute_uses(path: Path) -> list[tuple[int, str]]:
    """``(line, dotted name)`` of each attribute access that reaches a private name of another
    of the packages through a name its imports bound (``shear_env.reference._key``,
    ``K._helper`` after ``import core.kernels as K``)."""
    own = path.relative_to(ROOT).parts[0]
    tree = ast.parse(path.read_text(), str(path))
    names = _foreign_names(tree, own)
    out = []
    for node in ast.walk(tree):
        if not isinstance(node, ast.Attribute):
            continue
        attrs, base = [], node
        while isinstance(base, ast.Attribute):
            attrs.append(base.attr)
            base = base.value
        if not isinstance(base, ast.Name) or base.id not in names:
            continue
        attrs.reverse()
        # report the innermost access that is private (``a._b.c`` once, at ``a._b``)
        if _private(attrs[-1]) and not any(_private(a) for a in attrs[:-1]):
            out.append((node.lineno, ".".join([names[base.id], *attrs])))
    return sorted(set(out))


def violations(path: Path) -> list[str]:
    own = path.relative_to(ROOT).parts[0]
    bad = [
        f"{path.relative_to(ROOT)}:{line}: a private name of another package: {dotted}"
        for line, dotted in private_attribute_uses(path)
    ]
    for line, module, name in cross_package_imports(path):
        where = f"{path.relative_to(ROOT)}:{line}"
        parts = module.split(".")
        if any(_private(p) for p in parts) or (name and _private(name)):
            bad.append(f"{where}: a private name of another package: {module} {name}".rstrip())
        if PACKAGES.index(parts[0]) < PACKAGES.index(own):
            bad.append(f"{where}: {own} imports {parts[0]}, a layer above it")
    return bad


def sources():
    return sorted(p for pkg in PACKAGES for p in (ROOT / pkg).rglob("*.py"))


def test_every_package_is_scanned():
    assert {p.relative_to(ROOT).parts[0] for p in sources()} == set(PACKAGES)


@pytest.mark.parametrize("path", sources(), ids=lambda p: str(p.relative_to(ROOT)))
def test_imports_across_packages_are_public_and_point_down(path):
    assert violations(path) == []


def test_the_check_finds_a_private_import_and_an_upward_one(tmp_path, monkeypatch):
    pkg = tmp_path / "shear_env"
    pkg.mkdir()
    f = pkg / "bad.py"
    f.write_text(
        "from core.batch import BatchState\n"
        "from core.ensemble.runner import _Runner\n"
        "import core._version\n"
        "from agents import load_policy\n"
        "from core import __version__\n"
    )
    monkeypatch.setattr(__import__(__name__), "ROOT", tmp_path)
    got = violations(f)
    assert len(got) == 3
    assert "bad.py:2" in got[0] and "_Runner" in got[0]
    assert "bad.py:3" in got[1] and "core._version" in got[1]
    assert "bad.py:4" in got[2] and "a layer above" in got[2]


def test_the_check_finds_private_attributes_of_another_package(tmp_path, monkeypatch):
    pkg = tmp_path / "agents"
    pkg.mkdir()
    f = pkg / "bad.py"
    f.write_text(
        "import shear_env.reference\n"
        "import core.kernels as K\n"
        "from shear_env import reference as R\n"
        "from core import ModelConfig\n"
        "import agents\n"
        "x = shear_env.reference._key(1)\n"  # 6
        "y = K._helper\n"  # 7
        "z = R._cache.get(1)._inner\n"  # 8: once, at R._cache
        "ok = (K.public, R.Planner, ModelConfig.__name__, agents._own, shear_env.v1)\n"  # 9
        "def f(core):\n"
        "    return ModelConfig._fields\n"  # 11
    )
    monkeypatch.setattr(__import__(__name__), "ROOT", tmp_path)
    got = violations(f)
    assert [g.split(": ", 1)[0] for g in got] == [f"agents/bad.py:{n}" for n in (6, 7, 8, 11)]
    assert got[0].endswith("shear_env.reference._key") and got[1].endswith("core.kernels._helper")
    assert got[2].endswith("shear_env.reference._cache")
    assert got[3].endswith("core.ModelConfig._fields")
