"""Outputs of ``fleet identify``: the identified parameter set (YAML) and measured-vs-predicted figures.

Parameter-set file (usable as ``params: FILE`` or ``design_params: FILE`` in an experiment, read by
:func:`vehicles.load_param_set`, which uses ``vehicle`` and ``params`` only)::

    vehicle: tandem3dof
    description: ...
    params: {g: 9.8, m_h: 1.55, ...}          # every parameter; the identified ones replaced
    identification:
      source: LOG_DIR, vehicle: heli2, method: text
      estimates: {m_h: {value, unit, start, sd, sd_ols, ci95: [lo, hi]}, ...}
      plant: {motor_lag: s}                   # when fitted: set plant.motor_lag of the experiment
      fit_percent: {state: %}                 # held-out tail; fit_percent_train on the fitted part
      horizon_s, holdout, residual_sigma, n_residuals, condition

The file is written to a temporary name and renamed.
"""

from __future__ import annotations

import os
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import yaml  # noqa: E402

from ..units import display_factor  # noqa: E402
from .fit import LAG, FitResult, Record, measured, predict, windows  # noqa: E402


def parameter_document(result: FitResult) -> dict:
    """The YAML document of an identified parameter set (see the module docstring)."""
    estimates = {e.name: {"value": e.value, "unit": e.unit, "start": e.start, "sd": e.sd, "sd_ols": e.sd_ols,
                          "ci95": list(e.ci95)} for e in result.estimates}
    ident = {
        "source": result.source, "vehicle": result.vehicle, "method": result.method,
        "estimates": estimates,
        "fit_percent": result.fit_percent, "fit_percent_train": result.fit_percent_train,
        "horizon_s": result.horizon, "holdout": result.holdout, "residual_sigma": result.residual_sigma,
        "n_residuals": result.n_residuals, "condition": result.condition,
    }
    if any(e.name == LAG for e in result.estimates):
        ident["plant"] = {"motor_lag": result.motor_lag}
    return {
        "vehicle": result.vehicle_type,
        "description": f"{result.vehicle} identified from {result.source} "
                       f"({', '.join(e.name for e in result.estimates)}); fleet identify",
        "params": {k: float(v) for k, v in result.params.items()},
        "identification": _plain(ident),
    }


def _plain(obj):
    if isinstance(obj, dict):
        return {k: _plain(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_plain(v) for v in obj]
    if isinstance(obj, (np.floating, np.integer)):
        return obj.item()
    return obj


def write_parameter_set(path: Path, result: FitResult) -> Path:
    tmp = path.with_name(f".{path.name}.tmp")
    tmp.write_text(yaml.safe_dump(parameter_document(result), sort_keys=False))
    os.replace(tmp, path)
    return path


def prediction_figure(rec: Record, result: FitResult, path: Path, seconds: float = 10.0, keep: bool = False):
    """Measured states against the ``horizon``-ahead predictions of the start and the identified model,
    on the first ``seconds`` of the held-out tail (one panel per state, display units; legends right of
    each panel, never over the data). Returns the path, or the figure with ``keep``."""
    vt = rec.vtype
    H = int(round(result.horizon / rec.Ts))
    first = result.test_ticks[0]
    last = min(result.test_ticks[1], first + int(round(seconds / rec.Ts)))
    win = windows(first, last, H)
    y = measured(rec, win)
    before = predict(rec, {**rec.start}, rec.motor_lag, win)
    after = predict(rec, result.params, result.motor_lag, win)
    t = rec.t[win.starts[:, None] + np.arange(H + 1)[None, :]]
    cols = 2
    rows = int(np.ceil(vt.n / cols))
    fig, axes = plt.subplots(rows, cols, figsize=(16, 2.6 * rows), sharex=True, squeeze=False)
    for k, sig in enumerate(vt.states):
        ax = axes[k // cols, k % cols]
        f, unit = display_factor(sig.unit)
        for s in range(win.starts.size):
            first_row = s == 0
            ax.plot(t[s], f * y[s, :, k], color="k", lw=1.2, label="measured" if first_row else None)
            ax.plot(t[s], f * before[s, :, k], color="tab:red", lw=0.9, ls=":",
                    label="start model" if first_row else None)
            ax.plot(t[s], f * after[s, :, k], color="tab:blue", lw=1.0, ls="--",
                    label=f"identified (fit {result.fit_percent[sig.name]:.1f} %)" if first_row else None)
        ax.set_ylabel(f"{sig.name} [{'-' if unit in ('1', '') else unit}]")
        ax.grid(alpha=0.3)
        ax.legend(fontsize=7, loc="upper left", bbox_to_anchor=(1.01, 1.0), borderaxespad=0.0)  # beside the data
    for ax in axes[-1]:
        ax.set_xlabel("time [s]")
    for k in range(vt.n, rows * cols):
        axes[k // cols, k % cols].axis("off")
    names = ", ".join(f"{e.name} = {e.value:.4g} +- {1.96 * e.sd:.2g} {e.unit}" for e in result.estimates)
    fig.suptitle(f"{result.vehicle}: held-out data vs {result.horizon:g} s-ahead predictions\n{names}", fontsize=10)
    fig.tight_layout()
    tmp = path.with_name(f".{path.stem}.tmp.png")
    fig.savefig(tmp, dpi=110)
    if keep:
        os.replace(tmp, path)
        return fig
    plt.close(fig)
    os.replace(tmp, path)
    return path
