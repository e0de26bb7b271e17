"""fleet tune --pareto: front files with the documented columns, resumed studies, constraints kept off
the front, the figure's artists, the input effort columns and the reductions read off a front."""

from __future__ import annotations

import math
from types import SimpleNamespace

import numpy as np
import optuna
import pytest
import yaml
from sweep_helpers import ELEVATION, short_experiment

from fleet.cli import main
from fleet.experiment import load_experiment
from fleet.sweep.effort import effort_columns
from fleet.sweep.front_figure import draw_fronts
from fleet.sweep.pareto import (FRONT_COLUMNS, best_point, front_mask, front_rows, read_front, reduction,
                                reduction_table)


def point(strategy, error, damping, effort, feasible=True, shipped=False, **more):
    return {"strategy": strategy, "trial": 0, "shipped": shipped, "feasible": feasible, "violation": 0.0 if feasible
            else 0.5, "error": error, "leader_error": 3.0, "damping": damping, "effort_peak": effort,
            "effort_rms": effort / 10,
            "noise_rms": 0.0, "on_front": True, **more}


#: a synthetic front: serial buys error with effort and damping; an infeasible decentralized point beats all
SYNTHETIC = [point("serial", 10.0, 0.6, 1.0), point("serial", 8.0, 0.5, 2.0), point("serial", 6.0, 0.35, 3.0),
             point("decentralized", 7.0, 0.6, 1.5), point("decentralized", 4.0, 0.4, 3.0),
             point("decentralized", 0.5, 0.9, 0.1, feasible=False),
             point("centralized", 2.0, 0.55, 2.5), point("centralized", 1.0, 0.3, 4.0)]


def test_the_reduction_at_equal_damping_and_at_equal_effort_is_read_off_the_front():
    # damping >= 0.5: serial's best 8.0, decentralized's 7.0 (the infeasible 0.5 does not count), centralized 2.0
    assert reduction(SYNTHETIC, "decentralized", min_damping=0.5) == pytest.approx(1 - 7.0 / 8.0)
    assert reduction(SYNTHETIC, "centralized", min_damping=0.5) == pytest.approx(1 - 2.0 / 8.0)
    # damping >= 0.3: every feasible point; the best of each
    assert reduction(SYNTHETIC, "decentralized", min_damping=0.3) == pytest.approx(1 - 4.0 / 6.0)
    # peak effort <= 2: serial 8.0, decentralized 7.0, centralized none
    assert reduction(SYNTHETIC, "decentralized", max_effort=2.0) == pytest.approx(1 - 7.0 / 8.0)
    assert math.isnan(reduction(SYNTHETIC, "centralized", max_effort=2.0))
    # both bounds, and another effort column (rms = peak / 10 here)
    assert reduction(SYNTHETIC, "centralized", min_damping=0.5, max_effort=0.3, effort="effort_rms") == \
        pytest.approx(1 - 2.0 / 8.0)
    assert best_point(SYNTHETIC, "serial", min_damping=0.7) is None
    # a lazy leader: serial's best point tracks well behind a leader far off the reference
    lazy = SYNTHETIC + [point("serial", 2.0, 0.6, 0.5, leader_error=30.0)]
    assert reduction(lazy, "decentralized", min_damping=0.5) == pytest.approx(1 - 7.0 / 2.0)
    assert reduction(lazy, "decentralized", min_damping=0.5, max_leader=10.0) == pytest.approx(1 - 7.0 / 8.0)
    table = reduction_table(SYNTHETIC, [0.5], [2.0])
    assert table[0]["kind"] == "damping" and table[0]["decentralized.reduction"] == pytest.approx(0.125)
    assert table[1]["kind"] == "effort" and table[1]["serial.error"] == 8.0 and table[1]["serial.reduction"] == 0.0


def test_front_mask_keeps_exactly_the_non_dominated_points():
    pts = np.array([[1.0, 5.0], [2.0, 2.0], [3.0, 3.0], [5.0, 1.0], [2.0, 2.0], [1.0, 6.0]])
    # (3, 3) is dominated by (2, 2); (1, 6) by (1, 5); equal points do not dominate each other
    assert front_mask(pts).tolist() == [True, True, False, True, True, False]


def test_an_infeasible_trial_is_never_on_the_front_even_when_it_dominates():
    spec = [("error", "minimize"), ("effort_peak", "minimize"), ("damping", "maximize")]
    rows = [point("serial", 5.0, 0.4, 2.0), point("serial", 1.0, 0.9, 0.1, feasible=False),
            point("serial", 6.0, 0.3, 3.0), point("serial", 9.0, 0.5, 1.0, shipped=True)]
    front = front_rows(rows, spec)
    assert [(r["error"], r["on_front"]) for r in front] == [(5.0, True), (9.0, True)]  # (6, 0.3, 3) is dominated
    rows[3].update(effort_peak=2.5, damping=0.35)  # the shipped point now dominated by the first: kept, off the front
    assert [(r["error"], r["on_front"]) for r in front_rows(rows, spec)] == [(5.0, True), (9.0, False)]


def test_the_effort_columns_are_input_deviations_from_the_hover_trim():
    exp = load_experiment(ELEVATION)
    vt = exp.vehicles[0].vtype
    hover = vt.trim(vt.make_params([exp.vehicles[0].params]))[1][0]
    assert 0.6 < hover[0] < 0.8  # V per motor (reference-models.md: about 0.69 V)
    T, n = 1000, exp.N * vt.m
    t = np.arange(T) / exp.run.control_rate
    step = np.broadcast_to(hover, (T, exp.N, vt.m)).copy()
    step[T // 2:, 1, 0] += 1.0  # one motor 1 V above hover for half the run
    cols = effort_columns(exp, SimpleNamespace(t=t, u=step))
    assert cols["effort_peak"] == pytest.approx(1.0) and cols["effort_rms"] == pytest.approx(math.sqrt(0.5 / n))
    noisy = np.broadcast_to(hover, (T, exp.N, vt.m)).copy()
    noisy[::2, 2, 1] += 0.01  # a 0.01 V alternation on one motor: noise at the Nyquist rate, mean 0.005 V
    cols = effort_columns(exp, SimpleNamespace(t=t, u=noisy))
    assert cols["noise_rms"] == pytest.approx(0.005 / math.sqrt(n), rel=0.02)  # about its moving average
    assert cols["effort_peak"] == pytest.approx(0.01)


def test_the_figure_has_quantities_with_units_one_marker_per_strategy_and_the_shipped_weights():
    rows = [r for r in SYNTHETIC if r["feasible"]] + [point("serial", 9.0, 0.5, 2.2, shipped=True, on_front=False)]
    fig = draw_fronts(rows, {"error": "deg*s^0.5", "input": "V"}, "synthetic")
    axes = [ax for ax in fig.axes if ax.get_label() != "<colorbar>"]
    assert [ax.get_xlabel() for ax in axes] == ["peak |u - u_trim| [V]", "rms of u - u_trim [V]"]
    assert axes[0].get_ylabel() == "followers' L2 error, sum over outputs [deg*s^0.5]"
    assert any(ax.get_ylabel().endswith("[-]") for ax in fig.axes if ax.get_label() == "<colorbar>")
    for ax in axes:
        fronts = [c for c in ax.collections if c.get_sizes()[0] < 100]
        shipped = [c for c in ax.collections if c.get_sizes()[0] >= 100]
        paths = {tuple(map(tuple, c.get_paths()[0].vertices.round(3))) for c in fronts}
        assert len(fronts) == 3 and len(paths) == 3  # one marker shape per strategy
        assert len(shipped) == 1 and np.allclose(shipped[0].get_edgecolor()[0][:3], (0.839, 0.153, 0.157), atol=0.01)
        assert shipped[0].get_offsets()[0].tolist() == pytest.approx([2.2 if ax is axes[0] else 0.22, 9.0])
    fig.canvas.draw()
    legend = fig.legends[0].get_window_extent()
    assert all(not legend.overlaps(ax.get_window_extent()) for ax in fig.axes)  # never over data
    noisy = draw_fronts(rows, {"error": "deg*s^0.5", "input": "V"}, "synthetic", noise=True)
    labels = [ax.get_xlabel() for ax in noisy.axes if ax.get_label() != "<colorbar>"]
    assert len(labels) == 3 and labels[2].startswith("input noise rms") and labels[2].endswith("[V]")


@pytest.fixture(scope="module")
def tiny_study(tmp_path_factory):
    """Four trials per strategy on a 2 s elevation step, with a peak-input bound the shipped weights break."""
    tmp = tmp_path_factory.mktemp("pareto")
    exp = short_experiment(tmp, duration=2.0)
    doc = yaml.safe_load(exp.read_text())
    doc["design"]["strategies"] = {"serial": None, "centralized": doc["design"]["strategies"]["centralized"]}
    exp.write_text(yaml.safe_dump(doc, sort_keys=False))
    out = tmp / "fronts"
    args = ["tune", str(exp), "--out", str(out), "--pareto", "--trials", "5", "--seed", "3", "--scalar-r",
            "--allow-unsettled", "--min-damping", "0.2", "--max-input", "0.5", "--quiet"]
    code = main(args)
    return SimpleNamespace(out=out, args=args, code=code, storage=f"sqlite:///{out / 'study.db'}")


def studies(storage):
    return {s: optuna.load_study(study_name=f"liu2006_elevation_step:{s}:pareto", storage=storage)
            for s in ("serial", "centralized")}


@pytest.mark.slow
def test_a_tiny_pareto_study_writes_the_documented_front_and_keeps_infeasible_trials_off_it(tiny_study):
    assert tiny_study.code in (0, 2)
    for name in ("front.parquet", "front.csv", "front.png", "pareto.json", "study.db"):
        assert (tiny_study.out / name).is_file()
    rows = read_front(tiny_study.out / "front.parquet")
    assert read_front(tiny_study.out / "front.csv")[0].keys() == rows[0].keys()
    documented = {k for k in FRONT_COLUMNS if "<" not in k}
    assert documented <= set(rows[0]) and {k for k in rows[0] if k not in documented} == \
        {f"Q.{s}" for s in ("elevation", "pitch", "travel", "elevation_rate", "pitch_rate", "travel_rate",
                            "int_e_elevation", "int_e_travel")} | {"R.V_f", "R.V_b"}
    by = studies(tiny_study.storage)
    infeasible = {(s, t.number) for s, st in by.items() for t in st.trials if t.user_attrs["violation"] > 0}
    assert ("serial", 0) in infeasible and ("centralized", 0) in infeasible  # shipped weights: input use > 0.5
    for r in rows:
        assert not (r["on_front"] and (r["strategy"], r["trial"]) in infeasible)
        assert r["on_front"] <= (r["feasible"] and r["violation"] == 0)
    assert any(r["on_front"] for r in rows)  # some trial was feasible: the check above is not vacuous
    shipped = [r for r in rows if r["shipped"]]
    assert len(shipped) == 2 and not any(r["on_front"] for r in shipped)
    for st in by.values():  # the constraint went to Optuna; the objectives are the true values, not a penalty
        start = st.trials[0]
        assert start.user_attrs["start"] and start.values[0] < 100 and start.values[-1] > 0
        assert start.constraints == {"violation": start.user_attrs["violation"]}
        assert [d.name for d in st.directions] == ["MINIMIZE", "MINIMIZE", "MINIMIZE", "MAXIMIZE"]


@pytest.mark.slow
def test_a_pareto_study_resumes_without_recomputing(tiny_study):
    before = {s: [(t.number, t.datetime_complete) for t in st.trials] for s, st in studies(tiny_study.storage).items()}
    assert main(tiny_study.args) == tiny_study.code  # the same budget: nothing to run
    again = {s: [(t.number, t.datetime_complete) for t in st.trials] for s, st in studies(tiny_study.storage).items()}
    assert again == before
    args = list(tiny_study.args)
    args[args.index("--trials") + 1] = "7"
    main(args)
    for s, st in studies(tiny_study.storage).items():
        assert [(t.number, t.datetime_complete) for t in st.trials][:5] == before[s] and len(st.trials) == 7


def test_pareto_options_are_checked(tmp_path, capsys):
    exp = str(short_experiment(tmp_path))
    assert main(["tune", exp, "--out", str(tmp_path / "a"), "--pareto", "--sampler", "cmaes"]) == 2
    assert "--pareto tunes every strategy on its own" in capsys.readouterr().err
    assert main(["tune", exp, "--out", str(tmp_path / "b"), "--pareto", "--shared"]) == 2
    assert "--pareto tunes every strategy on its own" in capsys.readouterr().err
    assert main(["tune", exp, "--out", str(tmp_path / "c"), "--sampler", "nsga2"]) == 2
    assert "--sampler nsga2 is multi-objective" in capsys.readouterr().err


@pytest.mark.slow
@pytest.mark.dask
def test_a_pareto_study_runs_on_a_local_cluster(tmp_path):
    import logging

    from dask.distributed import Client, LocalCluster, get_task_stream

    from fleet.sweep.pareto import run_pareto_study
    from fleet.sweep.tune import Constraints, Space, Tuner

    exp = load_experiment(short_experiment(tmp_path, duration=2.0))
    tuner = Tuner(exp, Space.of(exp, (1e-3, 1e4), (1e-2, 1e2), scalar_r=True),
                  Constraints(min_damping=0.2, require_settling=False))
    with LocalCluster(n_workers=2, threads_per_worker=1, processes=True, host="127.0.0.1", dashboard_address=None,
                      silence_logs=logging.ERROR) as cluster, Client(cluster) as client, get_task_stream(client) as ts:
        study = run_pareto_study(tuner, "centralized", 4, f"sqlite:///{tmp_path / 'study.db'}", "tpe", 0,
                                 progress=False, engine="local", client=client)
    assert len({t["worker"] for t in ts.data if "evaluate" in t["key"]}) == 2
    assert len(study.trials) == 4 and all(t.state == optuna.trial.TrialState.COMPLETE for t in study.trials)
    assert all(len(t.values) == 4 and "violation" in t.constraints for t in study.trials)


def test_a_study_with_other_objectives_is_refused_not_mixed(tmp_path):
    from fleet.config.errors import ConfigError
    from fleet.sweep.pareto import run_pareto_study
    from fleet.sweep.tune import Constraints, Space, Tuner

    exp = load_experiment(short_experiment(tmp_path))
    storage = f"sqlite:///{tmp_path / 'study.db'}"
    old = optuna.create_study(storage=storage, study_name="liu2006_elevation_step:serial:pareto",
                              directions=["minimize"] * 4 + ["maximize"])
    old.set_user_attr("objectives", ["error", "effort_peak", "effort_rms", "noise_rms", "damping"])
    tuner = Tuner(exp, Space.of(exp, (1e-3, 1e4), (1e-2, 1e2)), Constraints())
    with pytest.raises(ConfigError, match="has the objectives"):
        run_pareto_study(tuner, "serial", 2, storage, progress=False)
    assert len(optuna.load_study(study_name="liu2006_elevation_step:serial:pareto", storage=storage).trials) == 0
