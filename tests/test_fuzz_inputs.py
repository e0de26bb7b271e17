"""Property: a mutated sweep file, rig configuration, security file or run folder gets a clear typed
error naming the file, or is read successfully, within 30 s and 2 GiB, never another exception.
The mutations are those of the experiment-file fuzz target (test_config_fuzz.py: wrong types, sign
flips, NaN/inf, huge values, deep nesting, alias bombs at any place) and, for run folders, the
crafted cases of crafted_runs.py with random byte damage. The same inputs run through the real CLI
in subprocesses in benchmarks/input_campaign.py."""

from __future__ import annotations

import resource
import time
from pathlib import Path

import pytest
import yaml
from crafted_runs import FILE_CASES, NPZ_CASES, craft
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from test_config_fuzz import MUTANTS, _mutated_text, _paths

ROOT = Path(__file__).resolve().parents[1]
SWEEPS = {p.name: yaml.safe_load(p.read_text()) for p in sorted((ROOT / "experiments" / "sweeps").glob("*.yaml"))}
#: rig configurations: a safety section, a Quanser board's hardware keys, both
RIGS = {"safety.yaml": {"safety": {"watchdog_periods": 25, "envelope": {"elevation": [-30, 40]}, "landing": -25,
                                   "descent_rate": 10}},
        "quanser.yaml": {"board_type": "q8_usb", "board_id": "0", "encoder_channels": [0, 1, 2],
                         "counts_per_rev": [4096, 4096, 8192], "encoder_sign": [1, -1, 1],
                         "encoder_offset": [-0.4712, 0.0, 0.0], "analog_channels": [0, 1], "amplifier_gain": 3.0,
                         "dac_limits": [-5.0, 5.0], "rate_filter": 0.0, "safety": {"watchdog_periods": 10}}}
#: lab security files (relative paths into the lab folder the fixture makes)
SECURITY = {"router.yaml": {"users_file": "secrets/users.txt", "acl": {"controllers": ["controller"],
                                                                       "fleets": ["lab"]}},
            "tls.yaml": {"acl": {"controllers": ["controller"]}, "users_file": "secrets/users.txt",
                         "tls": {"ca": "certs/ca.pem", "cert": "certs/router.pem", "key": "certs/router.key",
                                 "mutual": True}}}
FUZZ = settings(max_examples=40, deadline=None, derandomize=True,
                suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow])


@st.composite
def mutated(draw, documents: dict):
    name = draw(st.sampled_from(sorted(documents)))
    path = draw(st.sampled_from([p for p in _paths(documents[name]) if p]))
    return name, path, _mutated_text(documents[name], path, draw(st.sampled_from(MUTANTS)))


def bounded(call, path: Path, typed: tuple[type[BaseException], ...]) -> None:
    """``call()`` succeeds or raises one of ``typed`` with one line naming ``path``; 30 s, 2 GiB."""
    before = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    t0 = time.perf_counter()
    try:
        call()
    except typed as exc:
        text = str(exc)
        assert "\n" not in text and str(path) in text, f"{type(exc).__name__}: {text!r}"
    wall = time.perf_counter() - t0
    grown = (resource.getrusage(resource.RUSAGE_SELF).ru_maxrss - before) * 1024
    assert wall < 30.0, f"took {wall:.1f} s"
    assert grown < 2 * 1024**3, f"grew by {grown / 1024**3:.1f} GiB"


@pytest.fixture(scope="module")
def short_experiment(tmp_path_factory) -> Path:
    doc = yaml.safe_load((ROOT / "experiments" / "liu2006_elevation_step.yaml").read_text())
    doc["run"].update(duration=2.0, control_rate=200)
    path = tmp_path_factory.mktemp("exp") / "short.yaml"
    path.write_text(yaml.safe_dump(doc))
    return path


@FUZZ
@given(case=mutated(SWEEPS))
def test_mutated_sweep_files(tmp_path, short_experiment, case):
    from fleet.config import ConfigError
    from fleet.sweep.run import plan

    name, _, text = case
    path = tmp_path / name
    path.write_text(text)
    bounded(lambda: plan(short_experiment, path), path, (ConfigError,))


@FUZZ
@given(case=mutated(RIGS))
def test_mutated_rig_configurations(tmp_path, case):
    from fleet.bus.drivers import DriverError, QuanserConfig
    from fleet.config import ConfigError
    from fleet.config.safety import SafetyConfig

    name, _, text = case
    path = tmp_path / name
    path.write_text(text)
    bounded(lambda: SafetyConfig.for_vehicle("tandem3dof", path), path, (ConfigError,))
    if name == "quanser.yaml":
        bounded(lambda: QuanserConfig.load(path, 0.001), path, (DriverError,))


@pytest.fixture(scope="module")
def lab(tmp_path_factory) -> Path:
    from certs import make_pki

    root = tmp_path_factory.mktemp("lab")
    make_pki(root / "certs", clients=("controller",))
    (root / "secrets").mkdir()
    (root / "secrets" / "users.txt").write_text("controller:c0ntroller-Pw-91\n")
    (root / "secrets" / "users.txt").chmod(0o600)
    return root


@FUZZ
@given(case=mutated(SECURITY))
def test_mutated_security_files(lab, case):
    from fleet.bus.security import SecurityConfigError, load_security

    name, _, text = case
    path = lab / name
    path.write_text(text)
    bounded(lambda: load_security(path), path, (SecurityConfigError,))


@pytest.fixture(scope="module")
def real_run(tmp_path_factory, short_experiment) -> Path:
    from fleet.cli import main

    doc = yaml.safe_load(short_experiment.read_text())
    doc["design"]["strategies"] = ["serial"]
    doc["outputs"] = {"figures": False}
    path = short_experiment.with_name("serial.yaml")
    path.write_text(yaml.safe_dump(doc))
    out = tmp_path_factory.mktemp("run") / "run"
    assert main(["run", str(path), "--out", str(out), "--quiet"]) == 0
    return out


@FUZZ
@given(case=st.sampled_from(sorted(NPZ_CASES) + sorted(FILE_CASES)), damage=st.lists(
    st.tuples(st.integers(0, 10**9), st.integers(0, 255)), max_size=4))
def test_crafted_and_damaged_run_folders(tmp_path, real_run, case, damage):
    """A crafted case, then a few random bytes of log.npz overwritten (CRC errors, broken headers)."""
    import shutil

    from fleet.commands.report import load_run
    from fleet.config import ConfigError
    from fleet.dashboard.log_view import log_view
    from fleet.export import export

    folder = tmp_path / "run"
    shutil.rmtree(folder, ignore_errors=True)
    craft(real_run, folder, case)
    data = bytearray((folder / "log.npz").read_bytes())
    for offset, value in damage:
        data[offset % len(data)] = value
    (folder / "log.npz").write_bytes(bytes(data))
    for read in (lambda: export(folder, "mcap", folder / "out.mcap", progress=False), lambda: load_run(folder),
                 lambda: log_view(folder)):
        bounded(read, folder, (ConfigError,))
