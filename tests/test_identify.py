"""fleet identify: hidden-truth recovery and refusal of parameters the record does not determine."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
import yaml

import vehicles
from fleet.cli import main
from fleet.experiment import load_experiment, resolve_experiment
from fleet.identify.fit import IdentificationError, identify, load_record
from fleet.identify.report import write_parameter_set
from fleet.output import write_log, write_resolved_experiment
from fleet.pipeline import prepare, run_strategy

ROOT = Path(__file__).resolve().parents[1]
EXAMPLE = ROOT / "experiments" / "identify_tandem3dof.yaml"
COUNTS = 4096
RATE_SIGMA_DEG = 0.05


def fly(exp, out: Path) -> Path:
    """Simulate the experiment's first strategy and write log.npz + experiment.yaml as `fleet run` does."""
    prep = prepare(exp)
    log, _ = run_strategy(exp, prep, exp.strategies[0].name, progress=False)
    assert log.completed
    out.mkdir(parents=True, exist_ok=True)
    write_log(out / "log.npz", exp, exp.strategies[0].name, log)
    write_resolved_experiment(out / "experiment.yaml", exp)
    return out


def as_encoders_read_it(rec, seed: int):
    """The simulator logs the true state; a real rig logs what its sensors read. Turn the record into
    the latter: 4096-count encoder angles and Gaussian noise of 0.05 deg/s on the rates."""
    q = 2 * math.pi / COUNTS
    rec.x[:, :3] = np.round(rec.x[:, :3] / q) * q
    rec.x[:, 3:] += np.random.default_rng(seed).standard_normal(rec.x[:, 3:].shape) * math.radians(RATE_SIGMA_DEG)
    return rec


@pytest.mark.slow
def test_hidden_truth_is_recovered_within_the_reported_intervals(tmp_path):
    exp = load_experiment(EXAMPLE)
    exp.run.duration = 40.0
    truth = exp.vehicles[0].params
    book = vehicles.load_param_set("tandem3dof-liu2006", exp.vehicles[0].vtype)
    assert truth["m_h"] != book["m_h"] and truth["K_f"] != book["K_f"]  # the rig differs from the book
    assert exp.vehicles[0].plant.motor_lag == 0.03 and exp.vehicles[0].plant.encoder_counts == COUNTS
    rec = as_encoders_read_it(load_record(fly(exp, tmp_path / "run"), "heli2"), seed=5)
    assert rec.start["m_h"] == book["m_h"]  # the fit starts from the design model, not the truth
    result = identify(rec, ["m_h", "K_f", "motor_lag"], start_lag=0.01)
    want = {"m_h": truth["m_h"], "K_f": truth["K_f"], "motor_lag": 0.03}
    for e in result.estimates:
        lo, hi = e.ci95
        assert lo <= want[e.name] <= hi, (e.name, want[e.name], e.value, e.ci95)
        assert 1.96 * e.sd < 0.1 * want[e.name]  # informative, not a vacuous interval
        assert abs(e.start - want[e.name]) > 4 * e.sd  # the start was outside: the fit moved it
    assert min(result.fit_percent[k] for k in ("elevation", "pitch", "travel")) > 90
    # the parameter set is usable as an experiment's params
    path = write_parameter_set(tmp_path / "heli2-identified.yaml", result)
    doc = yaml.safe_load(EXAMPLE.read_text())
    doc["fleet"][0]["params"] = str(path)
    again = resolve_experiment(doc, tmp_path / "again.yaml")
    assert again.vehicles[0].params["m_h"] == pytest.approx(result.params["m_h"])


@pytest.fixture(scope="module")
def elevation_only_run(tmp_path_factory):
    """A flight that excites elevation only, without noise: pitch and travel never move."""
    doc = yaml.safe_load(EXAMPLE.read_text())
    doc["reference"] = {"elevation": doc["reference"]["elevation"]}
    doc["plant"] = {"model": "nonlinear", "motor_lag": 0.03}
    doc["run"]["duration"] = 12.0
    exp = resolve_experiment(doc, EXAMPLE)
    return fly(exp, tmp_path_factory.mktemp("elevation_only"))


def test_a_parameter_the_excitation_does_not_reach_is_refused_by_name(elevation_only_run, capsys):
    code = main(["identify", str(elevation_only_run), "--vehicle", "heli2", "--params", "K_f", "l_h", "--quiet"])
    err = capsys.readouterr().err
    assert code == 2
    assert "does not determine l_h" in err and "excitation does not reach it" in err
    assert not (elevation_only_run / "heli2-identified.yaml").exists()


def test_parameters_only_a_combination_of_which_matters_are_refused(elevation_only_run):
    rec = load_record(elevation_only_run, "heli2")
    with pytest.raises(IdentificationError, match="not separately identifiable") as err:
        identify(rec, ["m_h", "m_w", "K_f"])  # eps'' is invariant to scaling all three together
    assert all(name in str(err.value) for name in ("m_h", "m_w", "K_f"))


def test_bad_requests_name_what_is_wrong(elevation_only_run, tmp_path, capsys):
    assert main(["identify", str(elevation_only_run), "--vehicle", "heli9", "--params", "K_f"]) == 2
    assert "no vehicle 'heli9'" in capsys.readouterr().err
    assert main(["identify", str(elevation_only_run), "--vehicle", "heli2", "--params", "mass"]) == 2
    assert "--params mass: not a parameter of tandem3dof" in capsys.readouterr().err
    assert main(["identify", str(tmp_path), "--vehicle", "heli2", "--params", "K_f"]) == 2
    assert "log.npz: missing" in capsys.readouterr().err


def test_cli_writes_parameter_set_and_figure(elevation_only_run, tmp_path, capsys):
    out = tmp_path / "heli2.yaml"
    assert main(["identify", str(elevation_only_run), "--vehicle", "heli2", "--params", "m_h", "K_f", "--out", str(out)]) == 0
    doc = yaml.safe_load(out.read_text())
    assert doc["vehicle"] == "tandem3dof" and doc["params"]["m_h"] == pytest.approx(1.55, rel=1e-6) and doc["params"]["K_f"] == pytest.approx(0.66, rel=1e-6)
    assert set(doc["identification"]["fit_percent"]) == {s.name for s in vehicles.get_type("tandem3dof").states}
    assert out.with_suffix(".png").stat().st_size > 10_000
    assert "95 % interval" in capsys.readouterr().out


def test_prediction_figure_legends_sit_beside_the_data(elevation_only_run, tmp_path):
    import matplotlib.pyplot as plt

    from fleet.identify.report import prediction_figure

    rec = load_record(elevation_only_run, "heli2")
    result = identify(rec, ["m_h", "K_f"])
    fig = prediction_figure(rec, result, tmp_path / "p.png", keep=True)
    fig.canvas.draw()
    data = [ax.get_window_extent() for ax in fig.axes if ax.has_data()]
    legends = [ax.get_legend().get_window_extent() for ax in fig.axes if ax.get_legend() is not None]
    assert legends and not any(box.overlaps(d) for box in legends for d in data)
    assert all("[" in ax.get_ylabel() for ax in fig.axes if ax.has_data())
    plt.close(fig)


def test_identify_shows_progress_lines_off_a_terminal(elevation_only_run, tmp_path, capsys, monkeypatch):
    monkeypatch.setenv("HELILAB_PROGRESS_EVERY", "0")  # a line per update instead of one every 5 s
    out = tmp_path / "heli2.yaml"
    assert main(["identify", str(elevation_only_run), "--vehicle", "heli2", "--params", "m_h", "--out", str(out)]) == 0
    lines = [line for line in capsys.readouterr().err.splitlines() if line.startswith("identify heli2: ")]
    assert len(lines) > 3 and lines[-1].endswith(", done") and "model runs" in lines[0]
