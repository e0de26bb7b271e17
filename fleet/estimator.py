"""State estimators in the vehicles' controllers: from ``fleet[i].estimator`` to the kernel's arrays.

A vehicle with ``estimator: {type: kalman, ...}`` flies a steady-state Kalman filter designed on its
design model (the linearisation the gains are designed on), discrete at the control period
(:func:`designs.estimation.steady_state_kalman`): the controller kernel
(``control_step`` of :func:`fleet.sim.dispatch.plant_kernels`, the same in the simulator and the bus controllers) feeds back
the filter's estimate ``x0 + xh[k|k]`` of the whole state, corrected by the measured states only
(by default the encoder angles), so the rates come from the model instead of the measured (or,
on a real rig, finite-difference) rates. Units: SI in :class:`EstimatorSettings` (the YAML file
states display units).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from designs import DesignError
from designs.estimation import KalmanFilter, steady_state_kalman

from .config.errors import ConfigError
from .units import display_factor


class EstimatorConfigError(ConfigError):
    """A bad ``fleet[i].estimator`` section; ``where`` is its YAML path."""

    def __init__(self, where: str, message: str):
        super().__init__(f"{where}: {message}")
        self.where, self.message = where, message


@dataclass(frozen=True)
class EstimatorSettings:
    """One vehicle's filter, resolved: measured states (indices) and noise levels, SI units."""

    measured: tuple[int, ...]
    measurement_sigma: np.ndarray  # (len(measured),) Gaussian sigma of each measured state
    encoder_counts: int | None     # quantisation of the measured encoder angles (plant.encoder_counts)
    input_sigma: np.ndarray        # (m,) input disturbance, input units
    state_sigma: np.ndarray        # (n,) process-noise intensity, SI units per sqrt(s)
    where: str                     # YAML path, for messages


def resolve_estimator(spec, vtype, plant, where: str) -> EstimatorSettings | None:
    """Check ``spec`` (:class:`fleet.config.experiment.EstimatorSpec` or None) against the vehicle type
    and its truth-plant options, and convert it to SI; raises :class:`EstimatorConfigError`."""
    if spec is None:
        return None
    states = [s.name for s in vtype.states]
    inputs = [s.name for s in vtype.inputs]

    def index(name: str, names: list[str], key: str, kind: str) -> int:
        if name not in names:
            raise EstimatorConfigError(f"{where}.{key}", f"unknown {kind} {name!r} of {vtype.name}; known: "
                                                         f"{', '.join(names)}")
        return names.index(name)

    def si(k: int, value: float) -> float:
        return value / display_factor(vtype.states[k].unit)[0]

    if spec.measured is None:
        if not vtype.angle_states:
            raise EstimatorConfigError(f"{where}.measured", f"{vtype.name} has no encoder angles; name the measured "
                                                            f"states (of {', '.join(states)})")
        measured = tuple(vtype.angle_states)
    else:
        measured = tuple(index(name, states, f"measured[{q}]", "state") for q, name in enumerate(spec.measured))
        if len(set(measured)) != len(measured):
            raise EstimatorConfigError(f"{where}.measured", "each state at most once")
    sigma = np.zeros(len(measured))
    for q, k in enumerate(measured):  # default: what plant.noise says the sensor adds
        if states[k] in plant.noise:
            sigma[q] = si(k, plant.noise[states[k]])
    for name, value in spec.measurement_noise.items():
        k = index(name, states, f"measurement_noise.{name}", "state")
        if k not in measured:
            raise EstimatorConfigError(f"{where}.measurement_noise.{name}", "not a measured state of the filter "
                                       f"(measured: {', '.join(states[j] for j in measured)})")
        sigma[measured.index(k)] = si(k, value)
    counts = plant.encoder_counts
    for q, k in enumerate(measured):
        if sigma[q] <= 0 and not (counts and k in vtype.angle_states):
            raise EstimatorConfigError(f"{where}.measurement_noise", f"{states[k]} needs a positive noise level "
                                       "(measurement_noise, plant.noise or, for encoder angles, plant.encoder_counts)")
    su = np.zeros(vtype.m)
    for name, value in spec.input_noise.items():
        su[index(name, inputs, f"input_noise.{name}", "input")] = value
    sx = np.zeros(vtype.n)
    for name, value in spec.state_noise.items():
        k = index(name, states, f"state_noise.{name}", "state")
        sx[k] = si(k, value)
    if not su.any() and not sx.any():
        raise EstimatorConfigError(where, "the filter needs process noise: input_noise (per input) or state_noise "
                                          "(per state)")
    if plant.delay > 0:
        raise EstimatorConfigError(where, f"the filter assumes measurements without transport delay "
                                          f"(plant.delay = {plant.delay:g} s)")
    return EstimatorSettings(measured, sigma, counts, su, sx, where)


def design_filter(settings: EstimatorSettings, vtype, model, sample_period: float) -> KalmanFilter:
    """The steady-state filter of one vehicle on its design model; raises :class:`EstimatorConfigError`."""
    try:
        return steady_state_kalman(model, sample_period, settings.input_sigma, settings.measured,
                                   settings.encoder_counts, settings.measurement_sigma, settings.state_sigma,
                                   vtype.angle_states)
    except DesignError as exc:
        raise EstimatorConfigError(settings.where, str(exc)) from None


@dataclass
class EstimatorArrays:
    """The kernel's per-vehicle filter arrays (:class:`fleet.sim.kernels.Controller` ``est_*`` fields)."""

    est_on: np.ndarray
    est_xoff: np.ndarray
    est_uoff: np.ndarray
    est_Ad: np.ndarray
    est_Bd: np.ndarray
    est_M: np.ndarray
    est_meas: np.ndarray
    est_ny: np.ndarray
    est_x: np.ndarray

    def fields(self) -> dict[str, np.ndarray]:
        return dict(self.__dict__)


def estimator_arrays(exp, linear_models: list, xoff: np.ndarray, uoff: np.ndarray) -> EstimatorArrays:
    """Design every vehicle's filter (``exp.vehicles[i].estimator``) and pad them into flat arrays.

    The a priori estimate starts at the experiment's initial deviation (``fleet[i].initial``), which
    both the simulator and the agents know.
    """
    N = exp.N
    try:
        filters = [design_filter(v.estimator, v.vtype, linear_models[i], exp.control_period)
                   if v.estimator is not None else None for i, v in enumerate(exp.vehicles)]
    except EstimatorConfigError as exc:
        raise EstimatorConfigError(f"{exp.path}: {exc.where}", exc.message) from None
    nmax = max(v.vtype.n for v in exp.vehicles)
    mmax = max(v.vtype.m for v in exp.vehicles)
    ymax = max([len(f.measured) for f in filters if f is not None] + [1])
    arrays = EstimatorArrays(np.zeros(N, dtype=np.bool_), np.asarray(xoff, dtype=np.int64).copy(),
                             np.asarray(uoff, dtype=np.int64).copy(), np.zeros((N, nmax, nmax)),
                             np.zeros((N, nmax, mmax)), np.zeros((N, nmax, ymax)),
                             np.zeros((N, ymax), dtype=np.int64), np.zeros(N, dtype=np.int64),
                             np.zeros(int(xoff[-1])))
    for i, (v, f) in enumerate(zip(exp.vehicles, filters)):
        if f is None:
            continue
        n, m, ny = v.vtype.n, v.vtype.m, len(f.measured)
        arrays.est_on[i] = True
        arrays.est_Ad[i, :n, :n], arrays.est_Bd[i, :n, :m], arrays.est_M[i, :n, :ny] = f.Ad, f.Bd, f.M
        arrays.est_meas[i, :ny], arrays.est_ny[i] = f.measured, ny
        arrays.est_x[xoff[i] : xoff[i + 1]] = 0.0 if v.at_rest else v.initial  # a take-off ends at trim
    return arrays
