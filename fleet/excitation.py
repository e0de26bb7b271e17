"""Excitation signals for identification flights: PRBS and Schroeder-phased multisines.

They are reference segments like ``step`` and ``sine`` (:mod:`fleet.reference`): added to the
reference of the stabilising tracker, so an identification flight is closed-loop (the safe
default for ``tandem3dof``, whose travel axis is not stable open loop) and runs in simulation
and over the bus unchanged. Values are in display units (deg for angles, m for lengths),
deviations from trim, and zero outside ``[start, stop)``.

* ``prbs``: maximal-length pseudo-random binary sequence (``scipy.signal.max_len_seq``, an LFSR
  of ``order`` bits started from a state drawn from ``numpy.random.default_rng(seed)``),
  +-``amplitude``, switching only at multiples of ``clock`` seconds after ``start``. Its power is
  flat to within 3 dB up to about ``0.44 / clock`` Hz (Ljung, System Identification, sec. 13.3).
* ``multisine``: equal-amplitude harmonics of ``1 / period`` Hz inside ``band = [f_lo, f_hi]`` Hz
  with Schroeder's phases ``phi_k = -pi k (k - 1) / K`` (M. R. Schroeder, "Synthesis of
  low-peak-factor signals and binary sequences with low autocorrelation", IEEE Trans. IT 16(1),
  1970, eq 11), scaled so that its peak over one period is exactly ``amplitude``.

Amplitude limits: every excitation's peak is its ``amplitude`` (exact for both kinds), and
:func:`check_excitation` refuses a reference channel whose summed segment peaks around the
leader's trim could leave the vehicle type's default safety envelope (``fleet.bus.safety``); the
rig's safety supervisor still lands a vehicle that leaves it during the flight.
"""

from __future__ import annotations

import math
from typing import Annotated

import numpy as np
from pydantic import Field

from .config.base import NonNegative, Positive, Spec

class PrbsSpec(Spec):
    """``{prbs: {amplitude, clock, order, seed, start, stop}}``: amplitude in display units, times in s."""

    amplitude: Positive
    clock: Positive = Field(description="s between possible switches")
    order: Annotated[int, Field(ge=3, le=24)] = 10
    seed: Annotated[int, Field(ge=0, lt=2**63)] = 0
    start: NonNegative = 0.0
    stop: NonNegative | None = None


class MultisineSpec(Spec):
    """``{multisine: {amplitude, band, period, start, stop}}``: peak amplitude, band [f_lo, f_hi] Hz, period s."""

    amplitude: Positive
    band: Annotated[list[Positive], Field(min_length=2, max_length=2)]
    period: Positive
    start: NonNegative = 0.0
    stop: NonNegative | None = None


#: the reference-segment kinds of this module (added to :data:`fleet.config.experiment.SEGMENTS`)
SEGMENTS = {"prbs": PrbsSpec, "multisine": MultisineSpec}
KINDS = ("prbs", "multisine")


def is_excitation(segment: dict) -> bool:
    return any(kind in segment for kind in KINDS)


def excitation_values(segment: dict, t: np.ndarray) -> np.ndarray:
    """One ``prbs`` or ``multisine`` segment sampled at times t (s), display units."""
    kind = "prbs" if "prbs" in segment else "multisine"
    s = segment[kind]
    start, stop = float(s.get("start", 0.0)), s.get("stop")
    on = (t >= start - 1e-12) & ((t < stop - 1e-12) if stop is not None else True)
    tau = np.maximum(t - start, 0.0)
    wave = _prbs(s, tau) if kind == "prbs" else _multisine(s, tau)
    return np.where(on, wave, 0.0)


def _prbs(s: dict, tau: np.ndarray) -> np.ndarray:
    from scipy.signal import max_len_seq

    order = int(s.get("order", 10))
    rng = np.random.default_rng(int(s.get("seed", 0)))
    state = rng.integers(0, 2, order)
    if not state.any():
        state[0] = 1  # the all-zero LFSR state is the one that never leaves zero
    bits = max_len_seq(order, state=state)[0]
    index = np.floor(tau / float(s["clock"]) + 1e-9).astype(np.int64) % bits.size
    return float(s["amplitude"]) * (2.0 * bits[index] - 1.0)


def multisine_harmonics(s: dict) -> np.ndarray:
    """Harmonic numbers k (frequency k / period Hz) inside the band."""
    f0 = 1.0 / float(s["period"])
    lo, hi = s["band"]
    return np.arange(max(1, math.ceil(lo / f0 - 1e-9)), math.floor(hi / f0 + 1e-9) + 1)


def _multisine(s: dict, tau: np.ndarray) -> np.ndarray:
    k = multisine_harmonics(s)
    phases = -math.pi * np.arange(1, k.size + 1) * np.arange(k.size) / k.size  # Schroeder 1970, eq 11
    omega = 2.0 * math.pi * k / float(s["period"])
    grid = np.linspace(0.0, float(s["period"]), 64 * int(k.max()) + 1)  # peak over one period
    peak = np.max(np.abs(np.cos(np.outer(grid, omega) + phases).sum(axis=1)))
    return float(s["amplitude"]) * np.cos(np.outer(tau, omega) + phases).sum(axis=1) / peak


def check_excitation(segment: dict, where: str, control_rate: float) -> tuple[str, str] | None:
    """Semantic check of one excitation segment at YAML path ``where``: (path, message) or None."""
    kind = "prbs" if "prbs" in segment else "multisine"
    s = segment[kind]
    if s.get("stop") is not None and s["stop"] <= s.get("start", 0.0):
        return f"{where}.{kind}.stop", "must be after start"
    nyquist = 0.5 * control_rate
    if kind == "prbs":
        if s["clock"] * control_rate < 1.0 - 1e-9:
            return f"{where}.prbs.clock", f"{s['clock']:g} s is shorter than the control period {1 / control_rate:g} s"
        return None
    lo, hi = s["band"]
    if not lo < hi:
        return f"{where}.multisine.band", f"expected [f_lo, f_hi] with f_lo < f_hi Hz, got {s['band']}"
    if hi >= nyquist:
        return f"{where}.multisine.band", f"{hi:g} Hz is not below the Nyquist frequency {nyquist:g} Hz"
    if multisine_harmonics(s).size == 0:
        return (f"{where}.multisine.band",
                f"no harmonic of 1/period = {1 / s['period']:g} Hz lies in [{lo:g}, {hi:g}] Hz; lengthen the period "
                "or widen the band")
    return None


def peak(segment: dict) -> float:
    """Largest |value| a segment can take (display units)."""
    for kind in ("step", "prbs", "multisine"):
        if kind in segment:
            return abs(float(segment[kind].get("magnitude", segment[kind].get("amplitude", 0.0))))
    if "sine" in segment:
        return abs(float(segment["sine"].get("offset", 0.0))) + abs(float(segment["sine"]["amplitude"]))
    return max(abs(float(p[1])) for p in segment["waypoints"]["points"])


def envelope_problem(channel: str, segments: list[dict], trim_display: float, vehicle_type: str) -> str | None:
    """Refuse excitation on a channel whose worst-case reference (trim +- summed peaks) leaves the
    default safety envelope of ``vehicle_type``; None when it stays inside or there is no limit."""
    if not any(is_excitation(s) for s in segments):
        return None
    import vehicles

    limits = vehicles.get_type(vehicle_type).safety_defaults.get("envelope", {}).get(channel)
    if limits is None:
        return None
    reach = sum(peak(s) for s in segments)
    lo, hi = trim_display - reach, trim_display + reach
    if lo < limits[0] or hi > limits[1]:
        return (f"the excitation with the other segments can reach [{lo:.4g}, {hi:.4g}] (display units, absolute), "
                f"outside the {vehicle_type} safety envelope [{limits[0]:g}, {limits[1]:g}]; lower the amplitudes")
    return None
