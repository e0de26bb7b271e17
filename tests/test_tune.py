"""fleet tune: a few Optuna trials improve on the start, the study resumes, best.yaml flies."""

from __future__ import annotations

import json
import math

import numpy as np
import optuna
import pytest
import yaml
from sweep_helpers import ELEVATION, short_experiment

from fleet.cli import main
from fleet.experiment import load_experiment
from fleet.sweep.evaluate import Unit, evaluate
from fleet.sweep.scenarios import base_document
from fleet.sweep.tune import Constraints, violation


def sluggish(tmp_path):
    """The elevation experiment, 4 s, with weights far too small on the elevation error (slow, poor tracking;
    the objective is every vehicle's error: with the followers' alone a lazy leader would score well)."""
    path = short_experiment(tmp_path, duration=4.0)
    doc = yaml.safe_load(path.read_text())
    doc["design"] = {"Q": [0.01, 0.01, 1.0, 0.01, 0.01, 0.01, 0.01, 0.01], "R": [10.0, 10.0], "X0": "step",
                     "strategies": ["centralized"]}
    path.write_text(yaml.safe_dump(doc, sort_keys=False))
    return path


@pytest.mark.slow
def test_a_few_trials_improve_on_the_start_and_the_study_resumes(tmp_path, capsys):
    exp = sluggish(tmp_path)
    out = tmp_path / "tune"
    args = ["tune", str(exp), "--out", str(out), "--trials", "6", "--seed", "1", "--min-damping", "0",
            "--allow-unsettled", "--scalar-r", "--objective", "total_l2", "--quiet"]
    assert main(args) == 0
    result = json.loads((out / "tune.json").read_text())["groups"]["centralized"]
    assert result["start_feasible"] and result["best_value"] < 0.8 * result["start_value"]
    assert result["trials"] == 6 and (out / "convergence.png").stat().st_size > 10_000
    study = optuna.load_study(study_name="liu2006_elevation_step:centralized", storage=f"sqlite:///{out / 'study.db'}")
    assert len(study.trials) == 6
    assert main(args[:4] + ["--trials", "8"] + args[6:]) == 0  # resumed: two more trials, not eight
    study = optuna.load_study(study_name="liu2006_elevation_step:centralized", storage=f"sqlite:///{out / 'study.db'}")
    assert len(study.trials) == 8
    best = yaml.safe_load((out / "best.yaml").read_text())
    R = best["design"]["strategies"]["centralized"]["R"]
    assert len(R) == 2 and R[0] == R[1]
    assert main(["run", str(out / "best.yaml"), "--out", str(tmp_path / "run"), "--quiet"]) == 0
    report = json.loads((tmp_path / "run" / "report.json").read_text())
    tuned = json.loads((out / "tune.json").read_text())["groups"]["centralized"]["best"]["strategies"]["centralized"]
    assert report["totals"]["elevation"] == tuned["total"]["elevation"]  # fleet run flies what the tuner scored


#: the elevation step's weights before they were tuned under constraints (a random search for the L2 pattern)
OLD_WEIGHTS = {"Q": [2.23, 2.0, 141.0, 23.9, 0.0441, 5.24, 94.5, 0.527], "R": [0.642, 0.642]}


def old_step_covariance(exp) -> list:
    """The X0 = step of the old weights, with the 1e-3 ridge it had then (designs.weights explains why
    it is 0.3 now): an explicit matrix, so the old design is reproduced exactly."""
    from designs.weights import step_directions
    from fleet.pipeline import prepare

    aug = prepare(exp).aug
    V = step_directions(aug)
    VV = V @ V.T
    return (VV + 1e-3 * np.trace(VV) / aug.n * np.eye(aug.n)).tolist()


def test_the_damping_constraint_rejects_the_old_decentralized_gains_and_passes_the_shipped_ones():
    exp = load_experiment(ELEVATION)
    exp.run.duration = 3.0
    units = [Unit("nominal", "decentralized"), Unit("nominal", "centralized")]
    shipped = evaluate(base_document(exp), str(exp.path), units, dominant_floor=2.0)
    assert all(r["damping_min"] >= 0.3 for r in shipped)
    doc = base_document(exp)
    doc["design"].update(OLD_WEIGHTS, X0=old_step_covariance(exp))
    doc["design"]["strategies"]["centralized"] = {"Q": [0.214, 0.337, 38.5, 7.84, 0.0144, 8.3, 1600.0, 2.74],
                                                  "R": [2.06, 2.06]}
    dec, cen = evaluate(doc, str(exp.path), units, dominant_floor=2.0)
    # the old decentralized gain's least damped dominant pair is -0.125 +- 1.83j: zeta = -Re(s) / |s|
    assert dec["damping_min"] == pytest.approx(0.125 / math.hypot(0.125, 1.83), abs=0.002)  # 0.0681
    assert violation(dec, Constraints(min_damping=0.3, require_settling=False)) > 0.7
    assert cen["damping_min"] > 0.3
    assert violation(cen, Constraints(min_damping=0.3, require_settling=False)) == 0.0
    assert violation(cen, Constraints(min_damping=0.3, max_settling=0.5)) > 0  # 3 s run: no 0.5 s settling


def test_groups_and_strategy_options(tmp_path, capsys):
    assert main(["tune", str(ELEVATION), "--out", str(tmp_path), "--group", "serial,pid"]) == 2
    assert "--group serial,pid: pid is not a tuned strategy" in capsys.readouterr().err


@pytest.mark.slow
def test_robust_tuning_averages_over_the_sweep_plants(tmp_path):
    exp = sluggish(tmp_path)
    sweep = tmp_path / "plants.yaml"
    sweep.write_text(yaml.safe_dump({"parameters": {"m_h": {"target": "params.m_h", "values": [1.0, 1.1],
                                                            "relative": True}}}))
    out = tmp_path / "robust"
    assert main(["tune", str(exp), "--out", str(out), "--trials", "2", "--robust", str(sweep), "--min-damping", "0",
                 "--allow-unsettled", "--objective", "total_l2", "--quiet"]) == 0
    info = json.loads((out / "tune.json").read_text())
    assert info["scenarios"] == 2
    start = info["groups"]["centralized"]["start"]["strategies"]["centralized"]
    # the mean over the two plants: the nominal plant alone scores differently
    nominal = evaluate(base_document(load_experiment(exp)), str(exp), [Unit("n", "centralized")])[0]
    assert start["objective"] != pytest.approx(nominal["total.elevation"] + nominal["total.travel"], rel=1e-6)


@pytest.mark.slow
def test_cmaes_sampler_runs_from_the_experiment_weights(tmp_path):
    exp = sluggish(tmp_path)
    out = tmp_path / "cma"
    assert main(["tune", str(exp), "--out", str(out), "--trials", "4", "--sampler", "cmaes", "--min-damping", "0",
                 "--allow-unsettled", "--objective", "total_l2", "--quiet"]) == 0
    study = optuna.load_study(study_name="liu2006_elevation_step:centralized", storage=f"sqlite:///{out / 'study.db'}")
    assert len(study.trials) == 4 and study.trials[0].user_attrs.get("start")
    assert len({tuple(sorted(t.params.items())) for t in study.trials}) == 4  # the sampler moved


@pytest.mark.slow
@pytest.mark.dask
def test_trials_run_in_batches_on_a_local_cluster_and_improve_on_the_start(tmp_path):
    import logging

    from dask.distributed import Client, LocalCluster, get_task_stream

    from fleet.sweep.tune import Group, Space, Tuner, run_study

    exp = load_experiment(sluggish(tmp_path))
    tuner = Tuner(exp, Space.of(exp, (1e-3, 1e4), (1e-2, 1e2), scalar_r=True),
                  Constraints(min_damping=0.0, require_settling=False), objective="total_l2")
    storage = f"sqlite:///{tmp_path / 'study.db'}"
    with LocalCluster(n_workers=2, threads_per_worker=1, processes=True, host="127.0.0.1", dashboard_address=None,
                      silence_logs=logging.ERROR) as cluster, Client(cluster) as client, get_task_stream(client) as ts:
        study = run_study(tuner, Group(["centralized"]), 8, storage, "tpe", 1, progress=False, engine="local",
                          batch=2, client=client)
    tasks = [t for t in ts.data if "evaluate" in t["key"]]
    assert len(tasks) == 4 and len({t["worker"] for t in tasks}) == 2  # 4 tasks of 2 trials, on both workers
    trials = study.trials
    assert len(trials) == 8 and all(t.state == optuna.trial.TrialState.COMPLETE for t in trials)
    start = next(t for t in trials if t.user_attrs.get("start"))
    assert start.value < 1e6 and study.best_value < 0.8 * start.value
    # a trial's value is what the tuner scores in this process for its weights
    best = study.best_trial
    value, _ = tuner.score(Group(["centralized"]), tuner.space.weights(best.params))
    assert value == best.value


def test_tune_engine_options_are_checked(tmp_path, capsys):
    assert main(["tune", str(ELEVATION), "--out", str(tmp_path), "--engine", "dask"]) == 2
    assert "--engine dask needs --scheduler tls://HOST:PORT" in capsys.readouterr().err
    assert main(["tune", str(ELEVATION), "--out", str(tmp_path), "--batch", "0"]) == 2
    assert "--batch must be at least 1" in capsys.readouterr().err


def test_robust_designs_are_scored_on_their_nominal_closed_loop():
    """A design.models file (robust gains) tunes like any other: its damping is that of the nominal loop."""
    exp = load_experiment(ELEVATION.parent / "liu2006_heavy_rigs_robust.yaml")
    exp.run.duration = 2.0
    row, = evaluate(base_document(exp), str(exp.path), [Unit("nominal", "decentralized")], dominant_floor=2.0)
    assert row["status"] == "completed", row
    assert 0.0 < row["damping_min"] < 1.0 and np.isfinite(row["slowest_tau"])
