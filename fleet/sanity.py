"""Sanity checks of an experiment before it flies: scenarios that validate but
are almost certainly not what the author meant.

* **Envelope**: the output each vehicle is commanded to hold, ``trim + z_ss(t)``, leaves the vehicle
  type's safety envelope (``vtype.safety_defaults["envelope"]``, absolute, display units). ``z_ss`` is
  the steady state of the tracking topology, ``z = Gr r + Gz z`` (every vehicle on its command), i.e.
  ``z_ss = (I - Gz)^-1 Gr r`` with the topology's own command map, so followers with scaled edges are
  checked with the command they would get. A rig leaving its envelope lands (bus), and the design's
  linear model does not hold there.
* **After the run**: a reference segment that starts at or after ``run.duration`` is never flown.

The checks return sentences naming the YAML path; ``fleet run`` / ``fleet compare`` print them as
warnings, or refuse the experiment with ``--strict``.
"""

from __future__ import annotations

import numpy as np

from .experiment import Experiment, ExperimentError
from .reference import sampled
from .units import display_factor

#: most reference samples the envelope check evaluates (the run's ticks, thinned)
MAX_SAMPLES = 20_001


def sanity_warnings(exp: Experiment) -> list[tuple[str, str]]:
    """(YAML path, sentence) for every suspicious part of the scenario; empty when all is plausible."""
    return late_segments(exp) + envelope_warnings(exp)


def check(exp: Experiment, strict: bool, command: str) -> None:
    """Print each warning as ``fleet COMMAND: warning: FILE: PATH: ...`` on stderr, or raise
    :class:`ExperimentError` with the first one (and the count of the others) when ``strict``."""
    import sys

    found = sanity_warnings(exp)
    if strict and found:
        where, text = found[0]
        more = f" (and {len(found) - 1} more warning{'s' if len(found) > 2 else ''})" if len(found) > 1 else ""
        raise ExperimentError(f"{exp.path}: {where}: {text}{more}; refused because of --strict")
    for where, text in found:
        print(f"fleet {command}: warning: {exp.path}: {where}: {text}", file=sys.stderr)


def segment_start(segment: dict) -> tuple[str, float]:
    """(kind, time the segment first acts, s)."""
    kind = next(iter(segment))
    body = segment[kind]
    if kind == "step":
        return kind, float(body["time"])
    if kind == "waypoints":
        return kind, float(body["points"][0][0])
    return kind, float(body.get("start", 0.0))


def late_segments(exp: Experiment) -> list[tuple[str, str]]:
    found = []
    for channel, segments in exp.reference.items():
        for k, segment in enumerate(segments):
            kind, start = segment_start(segment)
            if start >= exp.run.duration:
                found.append((f"reference.{channel}[{k}].{kind}",
                              f"starts at t = {start:g} s, at or after the end of the run (run.duration = "
                              f"{exp.run.duration:g} s): it is never flown"))
    return found


def envelope_warnings(exp: Experiment) -> list[tuple[str, str]]:
    from designs import Topology

    ticks = exp.run.ticks
    stride = max(1, -(-ticks // MAX_SAMPLES))
    t = np.arange(0, ticks, stride) * exp.control_period
    r = sampled(exp, stride)
    N, p = exp.N, len(exp.channels)
    Gr, Gz = Topology.from_edges(N, exp.edges, unit_sum=False).command_matrices(p)
    try:
        z = np.linalg.solve(np.eye(N * p) - Gz, Gr @ r.T).T.reshape(t.shape[0], N, p)  # SI deviations
    except np.linalg.LinAlgError:  # a topology without a steady state: nothing to predict
        return []
    found = []
    for i, v in enumerate(exp.vehicles):
        envelope = dict(v.vtype.safety_defaults).get("envelope", {})
        trim = None
        for k, out in enumerate(v.vtype.outputs):
            if out.name not in envelope or k >= p:
                continue
            if trim is None:
                trim = v.vtype.trim(v.vtype.make_params([v.params]))[0][0]
            factor, unit = display_factor(out.unit)
            absolute = factor * (trim[v.vtype.output_states[k]] + z[:, i, k])
            lo, hi = envelope[out.name]
            outside = np.nonzero((absolute < lo) | (absolute > hi))[0]
            if outside.size:
                j = outside[np.argmax(np.abs(absolute[outside] - (lo + hi) / 2))]
                found.append((f"reference.{exp.channels[k]}",
                              f"{v.id} would be commanded to {out.name} = {absolute[j]:.4g} {unit} (absolute, trim "
                              f"{factor * trim[v.vtype.output_states[k]]:.4g} {unit}) at t = {t[j]:.4g} s, outside "
                              f"the {v.vtype.name} safety envelope [{lo:g}, {hi:g}] {unit}: a rig lands there and "
                              "the linear design does not hold"))
    return found
