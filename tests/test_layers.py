"""The layers import only downwards (issue 16): physics and the shared vocabulary
(``valverig.errors``) at the bottom, the database's repositories above them, the services
above those, the API on top; Issue comes from ``valverig.errors`` everywhere above physics."""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

PACKAGE = Path(__file__).parents[1] / "backend" / "valverig"


def _imports(path: Path) -> set[str]:
    """The ``valverig`` modules a file imports (at any depth, relative imports resolved)."""
    here = ["valverig", *path.relative_to(PACKAGE).with_suffix("").parts]
    out: set[str] = set()
    for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
        if isinstance(node, ast.Import):
            out |= {a.name for a in node.names}
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = here[:-node.level]  # a package's __init__ counts as a module in it
                mod = ".".join([*base, *([node.module] if node.module else [])])
            else:
                mod = node.module or ""
            out.add(mod)
            out |= {f"{mod}.{a.name}" for a in node.names}
    return {m for m in out if m == "valverig" or m.startswith("valverig.")}


def _layer(room: str) -> list[Path]:
    return sorted((PACKAGE / room).rglob("*.py"))


@pytest.mark.parametrize(("room", "above"), [
    ("physics", ("db", "services", "api", "worker", "bus", "snapshot")),
    ("db", ("services", "api", "worker", "bus")),
    ("services", ("api", "worker", "bus")),
])
def test_a_layer_never_imports_one_above_it(room: str, above: tuple[str, ...]):
    files = _layer(room)
    assert files
    bad = {f"{p.relative_to(PACKAGE)} -> {m}" for p in files for m in _imports(p)
           if any(m == f"valverig.{a}" or m.startswith(f"valverig.{a}.") for a in above)}
    assert not bad, sorted(bad)


def test_issue_comes_from_the_shared_vocabulary_above_physics():
    bad = {str(p.relative_to(PACKAGE)) for room in ("api", "db", "services")
           for p in _layer(room) if "valverig.physics.errors.Issue" in _imports(p)}
    assert not bad, sorted(bad)
