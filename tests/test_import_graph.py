"""The package boundaries: ``vehicles`` imports nothing of the project,
``designs`` only ``vehicles``, and the core of ``fleet`` nothing of ``fleet.bus`` (read from the
source, function-level imports included, so no lazy import can hide a cycle). Only the bus itself
and the faces that sit on it (the commands, the dashboard) may import the bus; no module is exempt."""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PROJECT = ("vehicles", "designs", "fleet")
#: the parts of fleet that sit on top of the bus (they may import it): the bus and its faces
ON_THE_BUS = ("fleet/bus/", "fleet/commands/", "fleet/dashboard/")


def imported(path: Path) -> set[str]:
    """Absolute names of every module ``path`` imports (relative imports resolved)."""
    package = ".".join(path.relative_to(ROOT).with_suffix("").parts[:-1])
    if path.name == "__init__.py":
        package = ".".join(path.relative_to(ROOT).parent.parts)
    names = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.Import):
            names.update(a.name for a in node.names)
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package.split(".")
                base = base[: len(base) - node.level + 1]
                module = ".".join(base + ([node.module] if node.module else []))
            else:
                module = node.module or ""
            names.add(module)
            names.update(f"{module}.{a.name}" for a in node.names)
    return names


def modules(top: str):
    return sorted((ROOT / top).rglob("*.py"))


def project(names: set[str]) -> set[str]:
    return {n for n in names if n.split(".")[0] in PROJECT}


@pytest.mark.parametrize("path", modules("vehicles"), ids=lambda p: str(p.relative_to(ROOT)))
def test_vehicles_import_nothing_of_the_project(path):
    assert {n for n in project(imported(path)) if not n.startswith("vehicles")} == set()


@pytest.mark.parametrize("path", modules("designs"), ids=lambda p: str(p.relative_to(ROOT)))
def test_designs_import_only_vehicles(path):
    assert {n for n in project(imported(path)) if n.split(".")[0] == "fleet"} == set()


@pytest.mark.parametrize("path", [p for p in modules("fleet") if not str(p.relative_to(ROOT)).startswith(ON_THE_BUS)],
                         ids=lambda p: str(p.relative_to(ROOT)))
def test_the_core_of_fleet_does_not_import_the_bus(path):
    assert {n for n in imported(path) if n.startswith("fleet.bus") or n.split(".")[0] == "zenoh"} == set()
