"""The command line starts fast: help and the model/design commands import nothing they do not use, and every subcommand explains itself."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
HEAVY = ("zenoh", "matplotlib", "fleet.bus", "numba", "scipy")
PROBE = """
import json, sys
from fleet.cli import main
try:
    code = main(sys.argv[1:])
except SystemExit as exc:
    code = exc.code
print(json.dumps({"code": code, "modules": sorted(m for m in sys.modules)}), file=sys.stderr)
"""


def loaded(*args: str, cwd: Path = ROOT) -> tuple[int, set[str]]:
    proc = subprocess.run([sys.executable, "-c", PROBE, *args], capture_output=True, text=True, timeout=120, cwd=cwd)
    report = json.loads(proc.stderr.strip().splitlines()[-1])
    return report["code"], set(report["modules"])


def heavy(modules: set[str], names=HEAVY) -> list[str]:
    return sorted(m for m in modules if any(m == n or m.startswith(n + ".") for n in names))


@pytest.mark.parametrize("args", [["--help"], ["model", "--help"], ["run", "--help"], ["rig", "--help"],
                                  ["schema", "--help"]])
def test_help_imports_no_heavy_module(args):
    code, modules = loaded(*args)
    assert code == 0
    assert heavy(modules, HEAVY + ("numpy",)) == []


def test_model_and_design_do_not_import_the_bus_or_matplotlib(tmp_path):
    code, modules = loaded("model", "tandem3dof", "--json")
    assert code == 0 and heavy(modules, ("zenoh", "matplotlib", "fleet.bus")) == []
    code, modules = loaded("design", str(ROOT / "experiments" / "liu2006_elevation_step.yaml"), "--out", str(tmp_path),
                           "--quiet", "--strategy", "serial")
    assert code == 0 and heavy(modules, ("zenoh", "matplotlib", "fleet.bus")) == []


def test_every_subcommand_has_a_description():
    from fleet.cli import build_parser

    parser = build_parser()
    sub = next(a for a in parser._actions if a.dest == "command")
    for name, p in sub.choices.items():
        assert p.description and len(p.description) > 40, f"fleet {name} --help has no description"
        assert any(a.help for a in p._actions if a.dest != "help"), name
