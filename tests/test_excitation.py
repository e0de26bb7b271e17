"""Excitation segments (prbs, multisine): values, spectra, schema and semantic checks."""

from __future__ import annotations

import copy
import math
from pathlib import Path

import numpy as np
import pytest
import yaml

from fleet.excitation import excitation_values, multisine_harmonics
from fleet.experiment import ExperimentError, load_experiment, resolve_experiment

ROOT = Path(__file__).resolve().parents[1]
EXAMPLE = ROOT / "experiments" / "identify_tandem3dof.yaml"


def test_prbs_is_binary_switches_on_its_clock_and_is_seeded():
    seg = {"prbs": {"amplitude": 3.0, "clock": 0.5, "order": 6, "seed": 2, "start": 1.0, "stop": 40.0}}
    t = np.arange(0, 45, 0.01)
    v = excitation_values(seg, t)
    on = (t >= 1.0) & (t < 40.0)
    assert np.all(v[~on] == 0) and set(np.unique(v[on])) == {-3.0, 3.0}
    switches = t[1:][np.diff(v) != 0]
    inside = switches[(switches > 1.0) & (switches < 40.0)]
    assert np.allclose((inside - 1.0) / 0.5, np.round((inside - 1.0) / 0.5), atol=1e-6)
    # a maximal-length sequence of order 6 has period 63 clocks and 32 ones per period
    bits = excitation_values({"prbs": {"amplitude": 1.0, "clock": 1.0, "order": 6, "seed": 2}}, np.arange(63.0))
    assert np.sum(bits > 0) == 32
    other = excitation_values({"prbs": {**seg["prbs"], "seed": 4}}, t)
    assert not np.array_equal(v, other)
    assert np.array_equal(v, excitation_values(copy.deepcopy(seg), t))


def test_multisine_peak_is_its_amplitude_and_power_stays_in_band():
    s = {"amplitude": 4.0, "band": [0.3, 2.0], "period": 10.0}
    Ts = 0.002
    t = np.arange(0, 10.0, Ts)  # one period
    v = excitation_values({"multisine": s}, t)
    assert abs(np.max(np.abs(v)) - 4.0) < 0.01
    spectrum = np.abs(np.fft.rfft(v)) / t.size
    freqs = np.fft.rfftfreq(t.size, Ts)
    k = multisine_harmonics(s)
    assert k[0] == 3 and k[-1] == 20
    in_band = np.isin(np.round(freqs * 10).astype(int), k) & np.isclose(freqs * 10, np.round(freqs * 10))
    assert np.sum(spectrum[~in_band] ** 2) < 1e-12 * np.sum(spectrum[in_band] ** 2)
    assert np.allclose(spectrum[in_band], spectrum[in_band][0], rtol=1e-6)  # equal amplitudes
    # Schroeder phases give a low crest factor: peak / rms well below sqrt(2 K) of aligned phases
    crest = np.max(np.abs(v)) / np.sqrt(np.mean(v ** 2))
    assert crest < 0.5 * math.sqrt(2 * k.size)


def _doc():
    return yaml.safe_load(EXAMPLE.read_text())


def test_example_identification_experiment_loads():
    exp = load_experiment(EXAMPLE)
    assert [s for s in exp.reference["elevation"] if "multisine" in s]
    assert [s for s in exp.reference["travel"] if "prbs" in s]


@pytest.mark.parametrize("change, where", [
    (lambda d: d["reference"]["elevation"][0]["multisine"].update(band=[1.0, 300.0]), "multisine.band"),
    (lambda d: d["reference"]["elevation"][0]["multisine"].update(band=[0.01, 0.02]), "multisine.band"),
    (lambda d: d["reference"]["travel"][0]["prbs"].update(clock=0.0005), "prbs.clock"),
    (lambda d: d["reference"]["travel"][0]["prbs"].update(stop=0.5), "prbs.stop"),
    (lambda d: d["reference"]["elevation"][0]["multisine"].update(amplitude=50.0), "safety envelope"),
    (lambda d: d["reference"]["travel"][0]["prbs"].update(speed=1), "unknown key"),
])
def test_bad_excitation_is_refused_with_its_yaml_path(change, where, tmp_path):
    doc = _doc()
    change(doc)
    with pytest.raises(ExperimentError) as err:
        resolve_experiment(doc, tmp_path / "x.yaml")
    assert where in str(err.value) and "x.yaml" in str(err.value)
