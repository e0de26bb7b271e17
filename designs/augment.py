"""The augmented tracking system of a fleet (Liu & Nowotny eqs 16 and 37).

Vehicle ``i`` contributes the augmented state ``[x_i, xi_i]``: its plant state as a deviation
from trim (``x_i = x - x0_i``) followed by the integral of its tracking error
``xi_i = int e_i dt`` (one entry per performance output). With the commands of a
:class:`~designs.topology.Topology`,

    continuous:  x_a' = A x_a + B u + E r,          e = Ce x_a + De r + e_offset
    discrete:    x_a[k+1] = A x_a[k] + B u[k] + E r[k]

where ``u`` is the stacked input deviation ``u - u0`` and ``r`` the reference in output units.
``e_offset = Gz z0 - z0`` collects the trim outputs ``z0_i = H_i x0_i`` (zero for every
shipped trim); it is a constant and does not affect any gain. The discrete system is the
ZOH discretisation of each plant with a forward-Euler integrator ``xi[k+1] = xi[k] + Ts e[k]``,
which is what a digital controller sampling at ``Ts`` computes.
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from typing import Sequence

import numpy as np

from vehicles import LinearModel

from .discrete import zoh
from .errors import DesignError
from .topology import Topology


@dataclass(frozen=True, eq=False)
class Layout:
    """Where every vehicle's signals live in the flat fleet arrays: the one layout of the designs, the
    simulator and the bus.

    Vehicle i owns the plant states ``xoff[i]:xoff[i+1]``, the inputs ``uoff[i]:uoff[i+1]`` and the
    augmented states ``aoff[i]:aoff[i+1]`` = ``[x_i, xi_i]`` (its n_i plant deviations, then its p error
    integrals); offsets are (N+1,) int64.
    """

    xoff: np.ndarray
    uoff: np.ndarray
    aoff: np.ndarray
    p: int

    @classmethod
    def of_sizes(cls, n: Sequence[int], m: Sequence[int], p: int) -> "Layout":
        """The layout of vehicles with n[i] states and m[i] inputs, each with p performance outputs."""
        def offsets(sizes) -> np.ndarray:
            return np.concatenate([[0], np.cumsum(sizes)]).astype(np.int64)

        return cls(offsets(n), offsets(m), offsets(np.add(n, p)), int(p))

    @classmethod
    def of(cls, fleet) -> "Layout":
        """The layout of a fleet whose ``vehicles`` carry their vehicle type as ``vtype`` (an experiment;
        :attr:`fleet.experiment.Experiment.layout` holds it, computed once)."""
        types = [v.vtype for v in fleet.vehicles]
        return cls.of_sizes([t.n for t in types], [t.m for t in types], types[0].p)

    @property
    def state_slices(self) -> tuple[slice, ...]:
        """Vehicle i's augmented states ``[x_i, xi_i]``."""
        return tuple(slice(int(a), int(b)) for a, b in zip(self.aoff[:-1], self.aoff[1:]))

    @property
    def input_slices(self) -> tuple[slice, ...]:
        """Vehicle i's inputs."""
        return tuple(slice(int(a), int(b)) for a, b in zip(self.uoff[:-1], self.uoff[1:]))


@dataclass(frozen=True)
class AugmentedSystem:
    """Stacked augmented system; matrices in deviation variables, see the module docstring.

    ``layout`` (:class:`Layout`) places vehicle i's augmented states and inputs (``state_slices[i]`` /
    ``input_slices[i]``). ``sample_period`` is None for continuous time, else the period ``Ts`` in seconds.
    """

    A: np.ndarray
    B: np.ndarray
    E: np.ndarray
    Cz: np.ndarray
    Ce: np.ndarray
    De: np.ndarray
    e_offset: np.ndarray
    layout: Layout
    state_labels: tuple[str, ...]
    input_labels: tuple[str, ...]
    names: tuple[str, ...]
    models: tuple[LinearModel, ...]
    topology: Topology
    p: int
    sample_period: float | None = None

    @property
    def state_slices(self) -> tuple[slice, ...]:
        return self.layout.state_slices

    @property
    def input_slices(self) -> tuple[slice, ...]:
        return self.layout.input_slices

    @property
    def n(self) -> int:
        return self.A.shape[0]

    @property
    def m(self) -> int:
        return self.B.shape[1]

    @property
    def n_vehicles(self) -> int:
        return len(self.models)

    @property
    def time_domain(self) -> str:
        return "continuous" if self.sample_period is None else "discrete"

    def plant_slice(self, i: int) -> slice:
        """Indices of vehicle i's plant deviation states ``x_i``."""
        s = self.state_slices[i]
        return slice(s.start, s.stop - self.p)

    def integral_slice(self, i: int) -> slice:
        """Indices of vehicle i's error integrals ``xi_i``."""
        s = self.state_slices[i]
        return slice(s.stop - self.p, s.stop)

    def single(self, i: int) -> "AugmentedSystem":
        """Vehicle i alone tracking r (paper eq 16), in the same time domain."""
        one = build_augmented([self.models[i]], Topology.serial_chain(1), names=[self.names[i]])
        return one if self.sample_period is None else one.discretise(self.sample_period)

    def to_statespace(self):
        """This system as a python-control ``StateSpace``: inputs ``[u; r]``, outputs ``[z; e]``
        (:func:`designs.statespace.augmented_statespace`)."""
        from .statespace import augmented_statespace

        return augmented_statespace(self)

    def closed_loop(self, K: np.ndarray):
        """The closed loop ``u = -K x_a`` as a python-control ``StateSpace``: inputs ``r``, outputs
        ``[z; e]`` (:func:`designs.statespace.closed_loop_statespace`)."""
        from .statespace import closed_loop_statespace

        return closed_loop_statespace(self, K)

    def discretise(self, sample_period: float) -> "AugmentedSystem":
        """ZOH plants, forward-Euler integrators: ``xi[k+1] = xi[k] + Ts e[k]``."""
        Ts = float(sample_period)
        if not np.isfinite(Ts) or Ts <= 0:
            raise DesignError(f"sample_period must be a positive number of seconds, got {sample_period!r}")
        if self.sample_period is not None:
            raise DesignError(f"system is already discrete (sample period {self.sample_period:g} s)")
        A = np.zeros_like(self.A)
        B = np.zeros_like(self.B)
        for i, model in enumerate(self.models):
            x, u = self.plant_slice(i), self.input_slices[i]
            A[x, x], B[x, u] = zoh(model.A, model.B, Ts)
            xi = self.integral_slice(i)
            A[xi] = Ts * self.Ce[i * self.p:(i + 1) * self.p]
            A[xi, xi] += np.eye(self.p)
        E = Ts * self.E
        return replace(self, A=A, B=B, E=E, sample_period=Ts)


def build_augmented(
    models: Sequence[LinearModel],
    topology: Topology,
    names: Sequence[str] | None = None,
) -> AugmentedSystem:
    """Stack the augmented tracking systems of ``models`` coupled by ``topology`` (paper eq 37).

    ``names`` label the vehicles (default: each model's ``vehicle_id``); they prefix the
    state and input labels, e.g. ``"heli1.elevation"``, ``"heli1.int_e_elevation"``,
    ``"heli1.V_f"``. Refused: a topology of another size, vehicles with different numbers
    of performance outputs, and a vehicle with more tracked outputs than inputs.
    """
    models = tuple(models)
    if not models:
        raise DesignError("build_augmented: no vehicle models given")
    names = _vehicle_names(models, names)
    if topology.n_vehicles != len(models):
        raise DesignError(f"topology has {topology.n_vehicles} vehicles, {len(models)} models were given")
    for name, model in zip(names, models):
        _check_model(name, model)
    p = _common_p(names, models)

    N = len(models)
    layout = Layout.of_sizes([mo.n for mo in models], [mo.m for mo in models], p)
    state_slices, input_slices = layout.state_slices, layout.input_slices
    n_aug, m_tot = int(layout.aoff[-1]), int(layout.uoff[-1])

    Cz = np.zeros((N * p, n_aug))
    z0 = np.zeros(N * p)
    A = np.zeros((n_aug, n_aug))
    B = np.zeros((n_aug, m_tot))
    for i, mo in enumerate(models):
        x = slice(state_slices[i].start, state_slices[i].start + mo.n)
        A[x, x] = mo.A
        B[x, input_slices[i]] = mo.B
        Cz[i * p:(i + 1) * p, x] = mo.H
        z0[i * p:(i + 1) * p] = mo.H @ mo.x0
    Gr, Gz = topology.command_matrices(p)
    Ce = Gz @ Cz - Cz
    E = np.zeros((n_aug, p))
    for i, s in enumerate(state_slices):
        xi = slice(s.stop - p, s.stop)
        A[xi] = Ce[i * p:(i + 1) * p]
        E[xi] = Gr[i * p:(i + 1) * p]

    state_labels, input_labels = [], []
    for name, mo in zip(names, models):
        state_labels += [f"{name}.{s.name}" for s in mo.states] + [f"{name}.int_e_{s.name}" for s in mo.outputs]
        input_labels += [f"{name}.{s.name}" for s in mo.inputs]
    return AugmentedSystem(
        A=A, B=B, E=E, Cz=Cz, Ce=Ce, De=Gr, e_offset=Gz @ z0 - z0,
        layout=layout,
        state_labels=tuple(state_labels), input_labels=tuple(input_labels),
        names=names, models=models, topology=topology, p=p,
    )




def _vehicle_names(models: tuple[LinearModel, ...], names: Sequence[str] | None) -> tuple[str, ...]:
    if names is None:
        names = [mo.vehicle_id or f"{mo.vehicle}{i + 1}" for i, mo in enumerate(models)]
    names = tuple(str(n) for n in names)
    if len(names) != len(models):
        raise DesignError(f"{len(names)} vehicle names for {len(models)} models")
    for i, name in enumerate(names):
        if names.index(name) != i:
            raise DesignError(f"vehicle name {name!r} is used by vehicles {names.index(name)} and {i}; "
                              "names label the augmented states and must be unique")
    return names


def _check_model(name: str, mo: LinearModel) -> None:
    n, m, p = len(mo.states), len(mo.inputs), len(mo.outputs)
    for label, M, shape in (("A", mo.A, (n, n)), ("B", mo.B, (n, m)), ("H", mo.H, (p, n))):
        M = np.asarray(M)
        if M.shape != shape:
            raise DesignError(f"vehicle {name} ({mo.vehicle}): {label} must have shape {shape} "
                              f"(from its {n} states, {m} inputs, {p} outputs), got {M.shape}")
        if not np.all(np.isfinite(M)):
            raise DesignError(f"vehicle {name} ({mo.vehicle}): {label} contains NaN or inf")
    if p > m:
        raise DesignError(f"vehicle {name} ({mo.vehicle}): {p} tracked outputs but only {m} inputs - more tracked "
                          "outputs than inputs cannot all be tracked (Liu & Nowotny, section III)")


def _common_p(names: tuple[str, ...], models: tuple[LinearModel, ...]) -> int:
    counts = {len(mo.outputs) for mo in models}
    if len(counts) > 1:
        listing = ", ".join(f"{nm} ({mo.vehicle}, p={len(mo.outputs)})" for nm, mo in zip(names, models))
        raise DesignError(f"vehicles have different numbers of performance outputs: {listing}; the topology "
                          "couples outputs channel by channel, so every vehicle must have the same p")
    return counts.pop()
