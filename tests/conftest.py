"""Test-session set-up. ``compiled_kernels`` compiles and caches the numba kernels once, before a
test starts rig and agent processes: on a fresh clone the cache is empty, and seven processes
compiling the same kernels at once on two cores take long enough to trip timeouts and watchdogs.
Tests marked ``bus`` get it automatically; in-process tests compile what they use themselves."""

from __future__ import annotations

import vehicles.blas  # noqa: F401  (first, as in every helilab process: one BLAS thread, see its docstring)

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


@pytest.fixture
def router_endpoint(tmp_path):
    """The endpoint of a real ``fleet router`` process on a free loopback port (its log in ``tmp_path``),
    ended by its PID after the test."""
    from fleet.bus.session import free_tcp_port, tcp_endpoint
    from procs import fleet_process, stop

    endpoint = tcp_endpoint(free_tcp_port())
    proc = fleet_process("router", "--listen", endpoint, log=tmp_path / "router.log")
    try:
        yield endpoint
    finally:
        stop(proc)
