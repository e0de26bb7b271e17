"""A second run of the same experiment compiles nothing.

The session fixture (conftest.py) has flown the shipped experiments once in this process, so
numba's and helilab's kernel caches (vehicles.codecache) hold every kernel they need; a fresh
process running one of them again, including the vehicles' batch Jacobians, must load them all.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]

CHILD = r"""
import json, sys
from numba.core import event

compiled = []

class Recorder(event.Listener):
    def on_start(self, ev):
        pass
    def on_end(self, ev):
        compiled.append(str(ev.data["dispatcher"].py_func.__qualname__))

with event.install_listener("numba:compile", Recorder()):
    from fleet.experiment import load_experiment
    from fleet.pipeline import prepare, run_strategy
    for name in ("liu2006_elevation_step", "pallett_height_step", "dzul2003_adaptive_altitude"):
        exp = load_experiment(f"{sys.argv[1]}/experiments/{name}.yaml")
        exp.run.duration = 0.05
        run_strategy(exp, prepare(exp), exp.strategies[0].name, progress=False)
print(json.dumps(compiled))
"""


def test_second_process_compiles_nothing():
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(ROOT), os.environ.get("PYTHONPATH", "")])}
    env.pop("HELILAB_PLUGINS", None)
    out = subprocess.run([sys.executable, "-c", CHILD, str(ROOT)], env=env, capture_output=True, text=True,
                         timeout=240)
    assert out.returncode == 0, out.stderr
    assert json.loads(out.stdout.strip().splitlines()[-1]) == []


def test_generated_modules_are_written_once_and_old_versions_pruned(tmp_path, monkeypatch):
    import time

    from vehicles import codecache

    monkeypatch.setenv(codecache.CACHE_ENV, str(tmp_path))
    first = codecache.load_generated("probe", "VALUE = 1\n")
    path = Path(first.__file__)
    assert first.VALUE == 1 and path.parent == tmp_path and path.read_text() == "VALUE = 1\n"
    stale = time.time() - (codecache.KEEP_DAYS + 1) * 86400
    os.utime(path, (stale, stale))
    (tmp_path / "__pycache__").mkdir()
    (tmp_path / "__pycache__" / f"{path.stem}.f-1.py311.nbi").write_text("")
    del sys.modules[first.__name__]
    again = codecache.load_generated("probe", "VALUE = 1\n")  # same text: the file is not rewritten
    assert again.VALUE == 1 and path.stat().st_mtime == stale
    second = codecache.load_generated("probe", "VALUE = 2\n")  # a new version prunes the stale one
    assert second.VALUE == 2 and not path.exists() and not list((tmp_path / "__pycache__").iterdir())
    assert [p.name for p in tmp_path.glob("probe_*.py")] == [Path(second.__file__).name]
    for name in (again.__name__, second.__name__):
        sys.modules.pop(name, None)
