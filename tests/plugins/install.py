"""Install tests/plugins/helilab_testplugins into a folder as pip would (no network, no wheel builder):
the package's files and a ``.dist-info`` with its METADATA and the entry points of its pyproject.toml,
so that ``importlib.metadata.entry_points`` finds them from a process with the folder on ``sys.path``."""

from __future__ import annotations

import shutil
import tomllib
from pathlib import Path

PACKAGE = Path(__file__).resolve().parent / "helilab_testplugins"


def install(site: Path) -> Path:
    """Copy the test plug-in package into ``site`` with its dist-info; returns ``site``."""
    project = tomllib.loads((PACKAGE / "pyproject.toml").read_text())["project"]
    site.mkdir(parents=True, exist_ok=True)
    for package in ("helilab_testplugins",):
        shutil.copytree(PACKAGE / package, site / package, ignore=shutil.ignore_patterns("__pycache__"))
    info = site / f"{project['name'].replace('-', '_')}-{project['version']}.dist-info"
    info.mkdir()
    (info / "METADATA").write_text(f"Metadata-Version: 2.1\nName: {project['name']}\nVersion: {project['version']}\n")
    groups = [f"[{group}]\n" + "".join(f"{name} = {value}\n" for name, value in entries.items())
              for group, entries in project["entry-points"].items()]
    (info / "entry_points.txt").write_text("\n".join(groups))
    (info / "RECORD").write_text("")
    return site
