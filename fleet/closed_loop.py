"""The closed loop of the design model, summarised for reports and the console: dominant damping
ratio and slowest time constant, for the fleet and per vehicle.

Per vehicle: the eigenvalues of its own diagonal block of A - B K on the augmented state. For a
block-triangular closed loop (serial and decentralized gains on a serial chain or leader-follower
graph) these are exactly the fleet's eigenvalues, vehicle by vehicle; for a centralized gain they
describe the vehicle's own loop with its neighbours' states frozen. Dominant modes: see
:func:`designs.modes.dominant_modes`, with the floor :data:`designs.modes.REPORT_FLOOR`.
"""

from __future__ import annotations

import numpy as np

from designs.modes import DOMINANT_FACTOR, REPORT_FLOOR, dominant_modes

DEFINITION = (f"closed loop of the design model (A - B K on the augmented state; discrete designs mapped by "
              f"s = ln(z)/Ts); dominant modes decay within {DOMINANT_FACTOR:g}x of the slowest mode or slower than "
              f"{REPORT_FLOOR:g} 1/s; damping = min -Re(s)/|s| over them; slowest time constant = 1/min(-Re(s)) s; "
              "per vehicle: its own diagonal block (exact for block-triangular closed loops)")


def _summary(Acl: np.ndarray, sample_period: float | None, labels, exp) -> dict:
    """Damping and slowest time constant of closed loop ``Acl``; ``slowest_mode``: the performance output
    whose state (or error integral) dominates the slowest mode's eigenvector, and whether the experiment's
    reference excites that output (a slow mode nothing excites, e.g. travel in an elevation step, is harmless)."""
    eigenvalues, vectors = np.linalg.eig(Acl)
    zeta, tau = dominant_modes(eigenvalues, sample_period, REPORT_FLOOR)
    finite = np.isfinite(zeta)
    out = {"dominant_damping": float(zeta) if finite else None,
           "slowest_time_constant_s": float(tau) if finite else None,
           "stable": bool(finite)}
    if finite:
        s = eigenvalues if sample_period is None else np.log(eigenvalues.astype(complex)) / sample_period
        weights = np.abs(vectors[:, int(np.argmin(-s.real))])
        label = labels[int(np.argmax(weights))].split(".", 1)[-1]
        output = next((c for c in exp.channels if label in (c, f"{c}_rate", f"int_e_{c}")), None)
        if output is not None:
            moving = any(seg for seg in exp.reference.get(output, []))
            out["slowest_mode"] = {"output": output, "excited": bool(moving)}
    return out


def design_system(exp, prep, name: str):
    """The augmented design model whose closed loop strategy ``name`` is judged on: its design's own
    system, or, for a robust design (it spans several systems), the nominal one at the design's rate."""
    system = getattr(prep.designs.get(name), "system", None)
    if system is None:
        system = prep.aug if exp.sample_period is None else prep.aug.discretise(exp.sample_period)
    return system


def closed_loop(exp, prep, name: str, K: np.ndarray, laws) -> dict | None:
    """The report's ``closed_loop`` section of strategy ``name`` with gain K; None when a vehicle flies a
    nonlinear law (its loop has no linear closed-loop matrix)."""
    if laws is not None and np.any(laws.law != 0):
        return None
    system = design_system(exp, prep, name)
    Acl = system.A - system.B @ K
    Ts = system.sample_period
    vehicles = []
    labels = system.state_labels
    for v, s in zip(exp.vehicles, system.state_slices):
        vehicles.append({"id": v.id, **_summary(Acl[s, s], Ts, labels[s], exp)})
    return {"definition": DEFINITION, "fleet": _summary(Acl, Ts, labels, exp), "vehicles": vehicles}


def closed_loop_text(section: dict | None) -> str:
    """One console line per vehicle."""
    if not section:
        return ""
    fmt = lambda v, f: "-" if v is None else format(v, f)  # noqa: E731
    lines = ["closed loop of the design model (dominant modes):"]
    for v in [*section["vehicles"], {**section["fleet"], "id": "fleet"}]:
        mode = v.get("slowest_mode")
        note = f"  (a {mode['output']} mode this reference does not excite)" if mode and not mode["excited"] else ""
        lines.append(f"  {v['id']:<12} damping {fmt(v['dominant_damping'], '.2f'):>5}   "
                     f"slowest time constant {fmt(v['slowest_time_constant_s'], '.2f'):>6} s{note}")
    return "\n".join(lines)
