"""``fleet tune`` resumes only a study it can trust: a crafted ``study.db`` (not a database, foreign
parameters, odd user attributes, a maximising study, a trial that was never evaluated) is refused in
one line naming the file, and a resumed trial this process did not score is scored again."""

from __future__ import annotations

import json
import math

import optuna
import pytest
import yaml
from optuna.distributions import FloatDistribution
from optuna.trial import TrialState, create_trial
from sweep_helpers import short_experiment

from fleet.cli import main
from fleet.experiment import load_experiment
from fleet.sweep.tune import Space

NAME = "liu2006_elevation_step:serial"


def experiment(tmp_path):
    """The elevation step, 2 s, serial only (one study)."""
    path = short_experiment(tmp_path, duration=2.0)
    doc = yaml.safe_load(path.read_text())
    doc["design"]["strategies"] = ["serial"]
    path.write_text(yaml.safe_dump(doc, sort_keys=False))
    return path


def space_of(path) -> dict[str, FloatDistribution]:
    exp = load_experiment(path)
    return {name: FloatDistribution(math.log10(lo), math.log10(hi))
            for name, _, _, (lo, hi) in Space.of(exp, (1e-3, 1e4), (1e-2, 1e2)).names()}


def crafted_study(out, dists, direction="minimize", **trial):
    """study.db in ``out`` holding one crafted COMPLETE trial (its parameters at the centre unless given)."""
    out.mkdir(parents=True, exist_ok=True)
    optuna.logging.set_verbosity(optuna.logging.WARNING)
    study = optuna.create_study(storage=f"sqlite:///{out / 'study.db'}", study_name=NAME, direction=direction)
    params = trial.pop("params", {name: (d.low + d.high) / 2 for name, d in dists.items()})
    study.add_trial(create_trial(state=TrialState.COMPLETE, value=trial.pop("value", 0.001), params=params,
                                 distributions=trial.pop("distributions", {n: dists.get(n, FloatDistribution(0, 1))
                                                                           for n in params}), **trial))
    return out


def tune(path, out, capsys) -> tuple[int, str]:
    code = main(["tune", str(path), "--out", str(out), "--trials", "1", "--engine", "serial", "--min-damping", "0",
                 "--allow-unsettled", "--quiet"])
    return code, capsys.readouterr().err


def test_a_never_evaluated_crafted_best_trial_is_scored_again_and_refused(tmp_path, capsys):
    path = experiment(tmp_path)
    out = crafted_study(tmp_path / "tune", space_of(path), user_attrs={"start": True})
    code, err = tune(path, out, capsys)
    assert code == 2 and f"{out / 'study.db'}: trial 0 stores the value 0.001, but its weights score" in err, err
    assert not (out / "tune.json").exists()


@pytest.mark.parametrize("craft, expected", [
    (lambda out, d: (out.mkdir(parents=True), (out / "study.db").write_bytes(b"not a database" * 100)),
     "not an Optuna study (DatabaseError"),
    (lambda out, d: crafted_study(out, d, params={"log10_Q.warp": 0.5},
                                  distributions={"log10_Q.warp": FloatDistribution(0, 1)}),
     "are not this search space's"),
    (lambda out, d: crafted_study(out, d, user_attrs={"details": "not a mapping"}),
     "user attribute 'details' is not one fleet tune writes"),
    (lambda out, d: crafted_study(out, d, user_attrs={"start": True, "eval": "os.system"}),
     "user attribute 'eval' is not one fleet tune writes"),
    (lambda out, d: crafted_study(out, d, params={n: v.high + 5 for n, v in d.items()},
                                  distributions={n: FloatDistribution(v.low, v.high + 10) for n, v in d.items()}),
     "is outside this search space"),
    (lambda out, d: crafted_study(out, d, direction="maximize"), "maximises; fleet tune minimises"),
], ids=["garbage", "foreign-parameters", "details-text", "foreign-attribute", "out-of-bounds", "maximise"])
def test_a_crafted_study_is_refused_in_one_line(tmp_path, capsys, craft, expected):
    path = experiment(tmp_path)
    out = tmp_path / "tune"
    craft(out, space_of(path))
    code, err = tune(path, out, capsys)
    assert code == 2 and "Traceback" not in err, err
    lines = err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith(f"fleet tune: error: {out / 'study.db'}: ") and expected in err, err


def test_a_study_fleet_tune_wrote_resumes_and_its_best_is_checked(tmp_path, capsys, monkeypatch):
    """A genuine study from an earlier process (another session mark): its best is scored again and matches."""
    path = experiment(tmp_path)
    out = tmp_path / "tune"
    assert tune(path, out, capsys)[0] == 0
    [trial] = optuna.load_study(study_name=NAME, storage=f"sqlite:///{out / 'study.db'}").trials
    monkeypatch.setattr("fleet.sweep.tune.SESSION", "a later process")
    code, err = tune(path, out, capsys)
    assert code == 0, err
    result = json.loads((out / "tune.json").read_text())["groups"]["serial"]
    assert result["best_value"] == trial.value and result["best"]["objective"] == trial.user_attrs["details"]["objective"]
