"""``fleet plot DIR``: the figure a person wants after the fact, drawn by the run's own figure code."""

from __future__ import annotations

from pathlib import Path

import pytest
import yaml

from fleet.cli import main

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def compared(tmp_path_factory):
    doc = yaml.safe_load((ROOT / "experiments" / "liu2006_elevation_step.yaml").read_text())
    doc["run"]["duration"] = 4.0
    doc["design"]["strategies"] = {"serial": None, "centralized": None}
    path = tmp_path_factory.mktemp("exp") / "step.yaml"
    path.write_text(yaml.safe_dump(doc))
    out = tmp_path_factory.mktemp("out") / "cmp"
    assert main(["compare", str(path), "--out", str(out), "--quiet"]) == 0
    return out


def test_plot_redraws_a_run_folder_with_the_run_figure_code(compared, tmp_path, monkeypatch):
    drawn = {}
    from fleet import plots

    original = plots.build_run_figure

    def spy(exp, strategy, log, what=None, window=None):
        drawn["fig"] = fig = original(exp, strategy, log, what, window)
        drawn["args"] = (strategy, what, window)
        return fig

    monkeypatch.setattr(plots, "build_run_figure", spy)
    out = tmp_path / "inputs.png"
    assert main(["plot", str(compared / "serial"), "--what", "inputs", "--window", "0.5", "2.5", "--out", str(out),
                 "--quiet"]) == 0
    assert out.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert drawn["args"] == ("serial", ["inputs"], (0.5, 2.5))
    axes = drawn["fig"].axes
    assert [ax.get_ylabel() for ax in axes] == ["inputs [V]"]
    assert axes[0].get_xlim() == pytest.approx((0.5, 2.5))


def test_plot_of_a_compare_folder_overlays_the_strategies(compared):
    assert main(["plot", str(compared), "--quiet"]) == 0
    assert (compared / "plot-elevation.png").is_file() and not (compared / "plot-travel.png").exists()


def test_plot_refuses_what_it_cannot_draw(compared, tmp_path, capsys):
    assert main(["plot", str(tmp_path)]) == 2
    assert "no log.npz" in capsys.readouterr().err
    assert main(["plot", str(compared / "serial"), "--window", "3", "1"]) == 2
    assert "T0 must be below T1" in capsys.readouterr().err
    assert main(["plot", str(compared / "serial"), "--what", "states"]) == 2  # no pitch moves in a pure elevation step
    assert "nothing to draw" in capsys.readouterr().err


def test_plot_refuses_a_log_of_another_fleet(compared, tmp_path, capsys):
    """A log.npz whose arrays do not fit the experiment next to it is named, not a traceback."""
    import shutil

    import numpy as np

    folder = tmp_path / "run"
    shutil.copytree(compared / "serial", folder)
    shutil.copy(compared / "experiment.yaml", folder / "experiment.yaml")
    with np.load(folder / "log.npz") as data:
        arrays = {k: data[k] for k in data.files}
    arrays["z"] = arrays["z"][:, :2]  # two vehicles' outputs in a three-vehicle experiment
    np.savez(folder / "log.npz", **arrays)
    assert main(["plot", str(folder)]) == 2
    err = capsys.readouterr().err
    assert "log.npz: z has 2 vehicles, meta 3" in err and "Traceback" not in err  # the bounded reader's check
