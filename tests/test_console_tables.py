"""Console tables: one total per unit in a mixed fleet, "vs serial" only when
there is something to compare, a summary instead of a column per vehicle for large fleets."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import yaml

from fleet.commands.common import error_table
from fleet.experiment import load_experiment
from fleet.report import tracking_report
from fleet.runlog import RunLog

ROOT = Path(__file__).resolve().parents[1]


def fake_reports(exp, errors: dict[str, list[float]]) -> dict[str, dict]:
    """Reports of each strategy with the given elevation errors (a real report, its numbers replaced)."""
    T, N, p = 3, exp.N, len(exp.channels)
    zeros = np.zeros((T, N, p))
    log = RunLog(t=np.arange(T) * 0.1, r=np.zeros((T, p)), z=zeros, c=zeros, x=np.zeros((T, N, 8)),
                 u=np.zeros((T, N, 2)), xi=zeros)
    reports = {}
    for name, errs in errors.items():
        rep = tracking_report(exp, name, log)
        rep["errors"]["elevation"] = errs
        rep["totals"]["elevation"] = float(sum(errs))
        reports[name] = rep
    return reports


def table_lines(text: str, output: str) -> list[str]:
    lines = text.splitlines()
    start = next(i for i, ln in enumerate(lines) if ln.startswith(output + " ["))
    end = lines.index("", start)
    return lines[start:end]


def test_mixed_fleet_has_one_total_per_unit():
    exp = load_experiment(ROOT / "experiments" / "mixed_fleet_elevation.yaml")
    rows = table_lines(error_table(exp, fake_reports(exp, {"serial": [10.0, 0.2, 0.1], "centralized": [5.0, 0.3, 0.3]})),
                       "elevation")
    assert rows[0] == "elevation [deg*s^0.5, m*s^0.5]"
    assert rows[1].split() == ["strategy", "e[heli]", "e[stand1]", "e[stand2]", "E[deg]", "E[m]",
                               "vs", "serial[deg]", "vs", "serial[m]"]
    assert rows[2].split() == ["serial", "10.000", "0.200", "0.100", "10.000", "0.300", "-", "-"]
    assert rows[3].split() == ["centralized", "5.000", "0.300", "0.300", "5.000", "0.600", "-50.0%", "+100.0%"]


def test_vs_serial_only_when_there_is_something_to_compare():
    exp = load_experiment(ROOT / "experiments" / "liu2006_elevation_step.yaml")
    alone = table_lines(error_table(exp, fake_reports(exp, {"serial": [1.0, 2.0, 3.0]})), "elevation")
    assert "vs serial" not in "\n".join(alone)
    assert alone[2].split() == ["serial", "1.000", "2.000", "3.000", "6.000"]
    no_serial = fake_reports(exp, {"decentralized": [1.0, 1.0, 1.0], "centralized": [1.0, 0.5, 0.5]})
    assert "vs serial" not in error_table(exp, no_serial)
    both = table_lines(error_table(exp, fake_reports(exp, {"serial": [1.0, 2.0, 3.0], "centralized": [1.0, 1.0, 1.0]})),
                       "elevation")
    assert both[1].split()[-2:] == ["vs", "serial"] and both[3].split()[-1] == "-50.0%"


def test_large_fleet_is_summarised(tmp_path):
    doc = yaml.safe_load((ROOT / "experiments" / "liu2006_elevation_step.yaml").read_text())
    doc["fleet"] = [{"id": f"heli{i + 1}", "type": "tandem3dof", "params": "tandem3dof-liu2006"} for i in range(30)]
    doc["design"]["strategies"] = {"serial": None, "decentralized": None}
    path = tmp_path / "thirty.yaml"
    path.write_text(yaml.safe_dump(doc))
    exp = load_experiment(path)
    errs = [1.0] * 30
    errs[16] = 4.0
    rows = table_lines(error_table(exp, fake_reports(exp, {"serial": errs, "decentralized": [0.5] * 30})), "elevation")
    assert rows[0] == "elevation [deg*s^0.5] (30 vehicles)"
    assert rows[1].split() == ["strategy", "mean", "e", "max", "e", "worst", "E", "vs", "serial"]
    assert rows[2].split() == ["serial", "1.100", "4.000", "heli17", "33.000", "-"]
    assert rows[3].split() == ["decentralized", "0.500", "0.500", "heli1", "15.000", "-54.5%"]
    assert max(len(r) for r in rows) < 100


def test_an_unexcited_output_says_so_instead_of_printing_noise():
    """An elevation-only step leaves travel errors of 1e-14: the table says "not excited"."""
    exp = load_experiment(ROOT / "experiments" / "liu2006_elevation_step.yaml")
    reports = fake_reports(exp, {"serial": [10.0, 5.0, 4.0], "centralized": [8.0, 4.0, 3.0]})
    for rep in reports.values():
        rep["errors"]["travel"] = [3e-14, 2e-14, 1e-14]
    text = error_table(exp, reports)
    assert "travel: not excited" in text and "e-14" not in text and "travel [" not in text
    assert table_lines(text, "elevation")  # the excited output keeps its table


def test_design_prints_the_ratio_only_for_comparable_weights(tmp_path, capsys):
    from fleet.cli import main

    path = ROOT / "experiments" / "liu2006_elevation_step.yaml"  # each strategy has its paper's own weights
    assert main(["design", str(path), "--out", str(tmp_path / "d")]) == 0
    out = capsys.readouterr().out
    from fleet.pipeline import comparable_strategies

    exp = load_experiment(path)
    names = [s.name for s in exp.strategies]
    same = set(comparable_strategies(exp, ["centralized", *[n for n in names if n != "centralized"]]))
    assert same != set(names)  # the case this test is about
    for name in names:
        line = next(ln for ln in out.splitlines() if ln.startswith(name))
        assert ("own weights: not comparable" in line) == (name not in same), line
        if name not in same:
            assert line.split()[2] == "-", line


def test_step_metrics_are_not_computed_for_excitation_references(tmp_path):
    """A multisine got basis: range and a PRBS a "step" of -12: they are not step references."""
    exp = load_experiment(ROOT / "experiments" / "identify_tandem3dof.yaml")
    T, N, p = 50, exp.N, len(exp.channels)
    t = np.arange(T) * 0.01
    r = np.zeros((T, p))
    r[10:, :] = 1.0
    z = np.zeros((T, N, p))
    log = RunLog(t=t, r=r, z=z, c=z, x=np.zeros((T, N, 6)), u=np.zeros((T, N, 2)), xi=z)
    rep = tracking_report(exp, "serial", log)
    for name in exp.channels:
        step = rep["vehicles"][0]["outputs"][name]["step_response"]
        assert step["basis"] == "not a step reference" and step["step"] is None and step["settling_time"] is None
    assert rep["vehicles"][0]["outputs"]["travel"]["step_response"]["reference"] == "prbs"


def test_a_slow_mode_nothing_excites_is_explained():
    """An elevation step's slowest closed-loop mode is travel's, which its reference never moves: the
    console line says so instead of alarming with a bare time constant."""
    from fleet.closed_loop import closed_loop, closed_loop_text
    from fleet.pipeline import design_strategies, prepare

    lines = {}
    for name in ("liu2006_elevation_step", "liu2006_trajectory"):
        exp = load_experiment(ROOT / "experiments" / f"{name}.yaml")
        prep = prepare(exp)
        gain = design_strategies(exp, prep, ["serial"], progress=False)["serial"].K
        section = closed_loop(exp, prep, "serial", gain, None)
        lines[name] = closed_loop_text(section)
        if name == "liu2006_elevation_step":
            assert section["fleet"]["slowest_mode"] == {"output": "travel", "excited": False}
    assert "a travel mode this reference does not excite" in lines["liu2006_elevation_step"]
    assert "does not excite" not in lines["liu2006_trajectory"]  # there travel moves
