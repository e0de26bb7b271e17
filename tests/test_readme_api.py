"""The README's "Python API" example runs as written (from the repository root)."""

from __future__ import annotations

import re
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def api_example() -> str:
    text = (ROOT / "README.md").read_text()
    section = text.split("\n## Python API\n", 1)[1].split("\n## ", 1)[0]
    blocks = re.findall(r"```python\n(.*?)```", section, re.S)
    assert len(blocks) == 1
    return blocks[0]


def test_readme_python_api_example_runs():
    proc = subprocess.run([sys.executable, "-c", api_example()], cwd=ROOT, capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr
    lines = proc.stdout.splitlines()
    assert lines[0] == "(6, 6) (24, 24)"
    assert lines[1].startswith("serial: K (6, 24), cost trace(P X0) = ")
    assert lines[2].startswith("decentralized: K (6, 24), cost trace(P X0) = ")
    assert lines[3].startswith("completed ['r -> heli1', 'heli1 -> heli2', 'heli2 -> heli3'] [")
    assert lines[4] == "(5001,) (5001, 3, 2)"  # ticks 0 .. 5 s at 1 kHz
