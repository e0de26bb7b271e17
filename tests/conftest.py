"""Test-session set-up: compile and cache the numba kernels once, before any test starts the
rig and agent processes. On a fresh clone the cache is empty, and seven processes compiling
the same kernels at once on two cores take long enough to trip timeouts and watchdogs."""

from __future__ import annotations

from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="session", autouse=True)
def compiled_kernels():
    from fleet.experiment import load_experiment
    from fleet.pipeline import prepare, run_strategy

    for name in ("liu2006_elevation_step", "dzul2003_adaptive_altitude", "pallett_height_step"):
        exp = load_experiment(ROOT / "experiments" / f"{name}.yaml")
        exp.run.duration = 0.05
        prep = prepare(exp)
        run_strategy(exp, prep, exp.strategies[0].name, progress=False)
        from fleet.bus.drivers import SimDriver

        driver = SimDriver(exp, 0, prep.models[0])
        driver.open()
        driver.warm_up()
        driver.read_sensors()
        driver.step()
    yield
