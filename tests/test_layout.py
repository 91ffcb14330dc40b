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


def violations(path: Path) -> list[str]:
    own = path.relative_to(ROOT).parts[0]
    bad = []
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
