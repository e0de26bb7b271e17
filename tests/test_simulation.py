"""The runner, the reports and the run/compare commands, end to end."""

from __future__ import annotations

import copy
import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import yaml

from fleet.experiment import resolve_experiment
from fleet.pipeline import prepare, run_strategy
from fleet.sim.kernels import measure

ROOT = Path(__file__).resolve().parents[1]
ELEVATION = ROOT / "experiments" / "liu2006_elevation_step.yaml"


def experiment(tmp_path: Path | None = None, **changes):
    doc = yaml.safe_load(ELEVATION.read_text())
    doc = copy.deepcopy(doc)
    for key, value in changes.items():
        section, _, field = key.partition("__")
        if field:
            doc.setdefault(section, {})[field] = value
        else:
            doc[section] = value
    return resolve_experiment(doc, (tmp_path or ELEVATION.parent) / "test.yaml")


def fleet_cli(*args: str, cwd: Path) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "fleet.cli", *args], cwd=cwd, capture_output=True, text=True,
                          timeout=600)


@pytest.fixture(scope="module")
def compare_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("compare")
    proc = fleet_cli("compare", str(ELEVATION), "--out", str(out), "--quiet", cwd=ROOT)
    assert proc.returncode == 0, proc.stderr
    return out


def test_compare_writes_the_output_contract(compare_run):
    data = json.loads((compare_run / "compare.json").read_text())
    assert list(data) == ["serial", "decentralized", "centralized"]
    for strategy, report in data.items():
        for key in ("experiment", "strategy", "norm", "units", "errors", "totals"):
            assert key in report
        assert report["status"] == "completed"
        for output in ("elevation", "travel"):
            assert len(report["errors"][output]) == 3
            assert report["totals"][output] == pytest.approx(sum(report["errors"][output]))
        assert (compare_run / strategy / "log.npz").is_file()
        assert (compare_run / strategy / f"liu2006_elevation_step-{strategy}.png").stat().st_size > 10_000
        design = json.loads((compare_run / f"design-{strategy}.json").read_text())
        assert np.all(np.isfinite(design["K"]))
    assert (compare_run / "compare-elevation.png").is_file()
    resolved = yaml.safe_load((compare_run / "experiment.yaml").read_text())
    assert resolved["provenance"]["helilab_version"]
    assert resolved["fleet"][0]["params"]["m_h"] == 1.44


def test_report_matches_an_independent_computation_from_the_log(compare_run):
    report = json.loads((compare_run / "serial" / "report.json").read_text())
    with np.load(compare_run / "serial" / "log.npz") as log:
        t, r, z = log["t"], log["r"], log["z"]
    deg = 180.0 / np.pi
    for k, output in enumerate(("elevation", "travel")):
        commands = [r[:, k]] + [z[:, i - 1, k] for i in (1, 2)]
        expected = []
        for i in range(3):
            e = deg * (commands[i] - z[:, i, k])
            expected.append(np.sqrt(np.sum(0.5 * (e[1:] ** 2 + e[:-1] ** 2) * np.diff(t))))
        assert report["errors"][output] == pytest.approx(expected, rel=1e-12, abs=1e-12)


def test_elevation_step_reproduces_the_papers_pattern(compare_run):
    """Liu & Nowotny Tables 9-10: followers' elevation errors fall >= 20 % serial -> decentralized and
    >= 80 % serial -> centralized, while the leader stays within 25 % of serial; and the control is one
    an engineer would sign: every vehicle settles (2 %) inside the run, dominant damping >= 0.3."""
    data = json.loads((compare_run / "compare.json").read_text())
    serial, dec, cen = (data[s]["errors"]["elevation"] for s in ("serial", "decentralized", "centralized"))
    followers = lambda e: e[1] + e[2]  # noqa: E731
    assert followers(cen) < followers(dec) <= 0.8 * followers(serial)
    assert followers(cen) <= 0.2 * followers(serial)
    for e in (dec, cen):
        assert abs(e[0] - serial[0]) <= 0.25 * serial[0]
    for name, report in data.items():
        for v in report["vehicles"]:
            assert v["outputs"]["elevation"]["step_response"]["settling_time"] is not None, (name, v["id"])
        for v in report["closed_loop"]["vehicles"] + [report["closed_loop"]["fleet"]]:
            assert v["dominant_damping"] >= 0.3, (name, v)


def test_divergence_stops_the_run_and_keeps_the_log(tmp_path):
    # a 0.8 s transport delay destabilises the loop; the travel axis runs away
    doc = yaml.safe_load(ELEVATION.read_text())
    doc["plant"]["delay"] = 0.8
    doc["design"]["strategies"] = ["serial"]
    doc["run"]["divergence_limit"] = 10.0
    path = tmp_path / "diverge.yaml"
    path.write_text(yaml.safe_dump(doc))
    proc = fleet_cli("run", str(path), "--out", str(tmp_path / "out"), "--quiet", cwd=tmp_path)
    assert proc.returncode != 0
    assert "aborted" in proc.stderr and "log up to that tick is kept" in proc.stderr
    with np.load(tmp_path / "out" / "log.npz") as log:
        meta = json.loads(str(log["meta"]))
        assert meta["status"].startswith("aborted")
        assert 0 < log["t"].shape[0] < 20001 and np.all(np.isfinite(log["t"]))
    report = json.loads((tmp_path / "out" / "report.json").read_text())
    assert report["status"].startswith("aborted") and report["duration"] < 20.0


def test_runs_are_deterministic_and_seeded(tmp_path):
    noisy = {"model": "nonlinear", "noise": {"elevation": 0.05, "travel_rate": 0.1}, "seed": 5,
             "encoder_counts": 4096}
    exp = experiment(tmp_path, plant=noisy, run={"duration": 3.0, "control_rate": 1000})
    prep = prepare(exp)
    a, _ = run_strategy(exp, prep, "serial", progress=False)
    b, _ = run_strategy(exp, prep, "serial", progress=False)
    np.testing.assert_array_equal(a.x, b.x)
    exp2 = experiment(tmp_path, plant={**noisy, "seed": 6}, run={"duration": 3.0, "control_rate": 1000})
    c, _ = run_strategy(exp2, prepare(exp2), "serial", progress=False)
    assert not np.array_equal(a.x, c.x)


def test_saturation_freezes_the_integrators(tmp_path):
    exp = experiment(tmp_path, run={"duration": 6.0, "control_rate": 1000},
                     reference={"elevation": [{"step": {"time": 1.0, "magnitude": 30.0}}]})
    for v in exp.vehicles:  # the controller clamps with the limits of its design model
        v.params = v.design_params = {**v.params, "V_max": 0.8}
    log, report = run_strategy(exp, prepare(exp), "serial", progress=False)
    assert np.nanmax(log.u) <= 0.8 + 1e-12
    saturated = np.any(log.u[:, 0] >= 0.8 - 1e-12, axis=1)
    assert saturated.sum() > 100
    k = np.nonzero(saturated[:-1] & saturated[1:])[0]
    np.testing.assert_array_equal(log.xi[k + 1, 0], log.xi[k, 0])  # clamped while saturated
    assert report["vehicles"][0]["peak_input"]["V_f"]["value"] == pytest.approx(0.8)


def test_linear_and_nonlinear_plants_agree_for_small_steps(tmp_path):
    small = {"elevation": [{"step": {"time": 0.5, "magnitude": 1.0}}]}
    runs = {}
    for model in ("linear", "nonlinear"):
        exp = experiment(tmp_path, plant={"model": model}, reference=small, run={"duration": 8.0})
        runs[model], _ = run_strategy(exp, prepare(exp), "centralized", progress=False)
    diff = np.max(np.abs(runs["linear"].z - runs["nonlinear"].z))
    assert diff < 0.02 * np.radians(1.0)


def test_friction_makes_small_travel_commands_stick(tmp_path):
    """Paper section V.C: hinge friction keeps the rig from correcting small travel errors."""
    ref = {"travel": [{"step": {"time": 0.5, "magnitude": 1.0}}]}
    sticky = {"model": "nonlinear", "friction": {"static": 0.2, "coulomb": 0.15, "viscous": 0.0}}
    exp = experiment(tmp_path, plant=sticky, reference=ref, run={"duration": 4.0})
    log, _ = run_strategy(exp, prepare(exp), "serial", progress=False)
    assert np.max(np.abs(log.z[:, 0, 1])) < 1e-9  # leader never leaves the stuck position
    exp = experiment(tmp_path, reference=ref, run={"duration": 4.0})
    free, _ = run_strategy(exp, prepare(exp), "serial", progress=False)
    assert np.max(np.abs(free.z[:, 0, 1])) > np.radians(0.1)


def test_measurement_quantises_and_adds_noise():
    S = np.array([0.1234567, 1.0])
    Y = np.empty(2)
    q = 2 * np.pi / 4096
    measure(S, np.array([0.0, 0.5]), np.array([q, 0.0]), Y)
    assert Y[0] == pytest.approx(round(0.1234567 / q) * q) and Y[1] == 1.5


def test_transport_delay_shifts_the_response(tmp_path):
    ref = {"elevation": [{"step": {"time": 0.5, "magnitude": 2.0}}]}
    exp0 = experiment(tmp_path, reference=ref, run={"duration": 3.0})
    exp1 = experiment(tmp_path, plant={"model": "nonlinear", "delay": 0.05}, reference=ref, run={"duration": 3.0})
    a, _ = run_strategy(exp0, prepare(exp0), "serial", progress=False)
    b, _ = run_strategy(exp1, prepare(exp1), "serial", progress=False)
    # the follower reacts to the leader's output only through measurements: 50 ticks later
    first = lambda log: int(np.argmax(np.abs(log.c[:, 1, 0]) > 1e-9))  # noqa: E731
    assert first(b) - first(a) == 50


def test_hundred_vehicles_in_one_run(tmp_path):
    doc = yaml.safe_load(ELEVATION.read_text())
    doc["fleet"] = [{"id": f"h{i}", "type": "tandem3dof", "params": {"set": "tandem3dof-liu2006",
                     "m_h": 1.44 + 0.002 * i}} for i in range(100)]
    doc["design"]["strategies"] = ["serial"]
    doc["run"] = {"duration": 2.0, "control_rate": 1000}
    exp = resolve_experiment(doc, tmp_path / "big.yaml")
    log, report = run_strategy(exp, prepare(exp), "serial", progress=False)
    assert log.z.shape == (2001, 100, 2) and len(report["errors"]["elevation"]) == 100
