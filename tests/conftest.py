"""Test-session set-up. ``compiled_kernels`` compiles and caches the numba kernels once, before a
test starts rig and agent processes: on a fresh clone the cache is empty, and seven processes
compiling the same kernels at once on two cores take long enough to trip timeouts and watchdogs.
Tests marked ``bus`` get it automatically; in-process tests compile what they use themselves."""

from __future__ import annotations

from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


def pytest_collection_modifyitems(items):
    for item in items:
        if item.get_closest_marker("bus") is not None:
            item.fixturenames.insert(0, "compiled_kernels")


@pytest.fixture(scope="session")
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
