"""The per-tick kernels do no reference counting inside the tick (fleet.sim.tick, "Reference counts").

A reference-count pair that numba cannot prune is an atomic add per array per call: a guard such as
``ctrl.est_on.any()`` or a linear-model branch taking slices of the Plant's arrays made ``control_step``
and ``plant_advance`` three to four times slower. The kernels are compiled afresh in a child process
(empty ``NUMBA_CACHE_DIR``: numba cannot show the LLVM IR of cached code) and the ``NRT_incref`` calls
of each kernel's own function are counted (``plant_advance``, holding the inlined ``fleet_deriv``, and
``control_step``), for a nonlinear and a linear plant with motor lag.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]

CHILD = r"""
import copy, json, re, sys, warnings
import yaml
from pathlib import Path
from fleet.experiment import resolve_experiment
from fleet.pipeline import gains, prepare
from fleet.sim.dispatch import plant_kernels
from fleet.sim.runner import simulate

root = Path(sys.argv[1])
doc = yaml.safe_load((root / "experiments" / "liu2006_elevation_step.yaml").read_text())
for model, lag in (("nonlinear", 0.0), ("linear", 0.03)):
    d = copy.deepcopy(doc)
    d["plant"]["model"], d["plant"]["motor_lag"], d["run"]["duration"] = model, lag, 0.05
    exp = resolve_experiment(d, root / "experiments" / "refcounts.yaml")
    prep = prepare(exp)
    K, laws = gains(exp, prep, "serial")
    simulate(exp, K, prep.aug.Ce, prep.aug.De, prep.models, progress=False)
kernels = plant_kernels()
counts = {}
for name in ("plant_advance", "control_step"):
    for ir in getattr(kernels, name).inspect_llvm().values():
        own = [f for f in re.split(r"\ndefine ", ir) if re.match(r"[^@]*@_ZN\d+plant_\w+?\d+" + name, f)]
        counts.setdefault(name, []).append(sum(f.count("@NRT_incref") for f in own))
print(json.dumps(counts))
"""


@pytest.mark.slow
def test_tick_kernels_keep_no_reference_counts(tmp_path):
    env = dict(os.environ, NUMBA_CACHE_DIR=str(tmp_path / "numba"), PYTHONPATH=str(ROOT))
    out = subprocess.run([sys.executable, "-c", CHILD, str(ROOT)], env=env, capture_output=True, text=True,
                         timeout=600, cwd=tmp_path)
    assert out.returncode == 0, out.stderr[-3000:]
    counts = json.loads(out.stdout.strip().splitlines()[-1])
    assert set(counts) == {"plant_advance", "control_step"} and all(counts.values()), counts
    # fleet_deriv is inlined into plant_advance: called with the Plant record, it cost 20 increfs per step
    assert all(c == 0 for c in counts["plant_advance"]), f"NRT_incref in plant_advance: {counts}"
    assert all(c == 0 for c in counts["control_step"]), f"NRT_incref in control_step: {counts}"
