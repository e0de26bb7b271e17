"""The common interface every vehicle type implements.

Conventions (all vehicle types):

* SI units, angles in radians, time in seconds; a type may use other input units
  (``vstand_rotor`` takes microseconds) and says so in its :class:`Signal` entries.
* Batch evaluation: ``x`` has shape ``(N, n)``, ``u`` shape ``(N, m)`` and parameters
  are a :class:`ParamArray` holding one row of values per instance (shape ``(N, n_params)``).
* Each type supplies a per-instance right-hand side ``rhs(x, u, p, dx)`` compiled with
  numba (1-D arrays, result written into ``dx``) and its analytic Jacobian
  ``jac(x, u, p, A, B)``. The batch functions :meth:`VehicleType.f` and
  :meth:`VehicleType.jacobians` loop over instances inside compiled code, so evaluating
  100 vehicles is one call.
* The performance output is linear in the state, ``z = H x``.
* A type registers itself in its own module with :func:`vehicles.registry.register`; besides its
  model it declares the rig's safety defaults and its display units (class attributes below);
  which rig drivers can fly it, each driver decides (``fleet.bus.drivers``).
"""

from __future__ import annotations

import sys
import types
from abc import ABC, abstractmethod
from dataclasses import dataclass, field
from typing import Any, Callable, ClassVar, Mapping, Sequence

import numpy as np

from .codecache import file_digest, load_generated
from .errors import ModelError
from .units import DEFAULT_DISPLAY


@dataclass(frozen=True)
class Signal:
    """A named state, input or output with its unit."""

    name: str
    unit: str
    description: str = ""


@dataclass(frozen=True)
class ParamSpec:
    """One model parameter: unit, physical bounds and meaning.

    ``minimum``/``maximum`` are inclusive unless ``exclusive_minimum`` is set
    (e.g. a mass must be strictly positive).
    """

    name: str
    unit: str
    description: str
    minimum: float | None = None
    maximum: float | None = None
    exclusive_minimum: bool = True

    def check(self, value: float) -> str | None:
        """Return an error message for an impossible value, or None."""
        if not np.isfinite(value):
            return f"must be finite, got {value}"
        if self.minimum is not None:
            if self.exclusive_minimum and not value > self.minimum:
                return f"must be > {self.minimum:g}, got {value:g}"
            if not self.exclusive_minimum and not value >= self.minimum:
                return f"must be >= {self.minimum:g}, got {value:g}"
        if self.maximum is not None and not value <= self.maximum:
            return f"must be <= {self.maximum:g}, got {value:g}"
        return None


class ParamArray:
    """Parameters of N instances of one vehicle type, one row per instance.

    ``values[i, k]`` is parameter ``names[k]`` of instance ``i``; ``p["m_h"]`` returns
    the column (shape ``(N,)``). Rows are what the compiled kernels receive.
    """

    def __init__(self, names: Sequence[str], values: np.ndarray):
        values = np.atleast_2d(np.asarray(values, dtype=float))
        if values.shape[1] != len(names):
            raise ModelError(f"parameter array has {values.shape[1]} columns for {len(names)} names")
        self.names = tuple(names)
        self.values = np.ascontiguousarray(values)
        self._index = {n: k for k, n in enumerate(self.names)}

    def __len__(self) -> int:
        return self.values.shape[0]

    def __getitem__(self, name: str) -> np.ndarray:
        try:
            return self.values[:, self._index[name]]
        except KeyError:
            raise ModelError(f"unknown parameter {name!r}; known: {', '.join(self.names)}") from None

    def row(self, i: int) -> dict[str, float]:
        """Parameters of instance ``i`` as a plain dict."""
        return {n: float(v) for n, v in zip(self.names, self.values[i])}

    def take(self, indices: Sequence[int] | np.ndarray) -> "ParamArray":
        return ParamArray(self.names, self.values[np.asarray(indices)])


@dataclass
class LinearModel:
    """Linearisation of one vehicle instance at its trim.

    Deviation variables: ``dx' = A dx + B du``, ``dz = H dx`` with ``dx = x - x0`` and
    ``du = u - u0``. Units as in ``states``/``inputs``/``outputs``.
    """

    vehicle: str
    states: tuple[Signal, ...]
    inputs: tuple[Signal, ...]
    outputs: tuple[Signal, ...]
    x0: np.ndarray
    u0: np.ndarray
    A: np.ndarray
    B: np.ndarray
    H: np.ndarray
    params: dict[str, float] = field(default_factory=dict)
    vehicle_id: str = ""

    @property
    def n(self) -> int:
        return self.A.shape[0]

    @property
    def m(self) -> int:
        return self.B.shape[1]

    @property
    def p(self) -> int:
        return self.H.shape[0]

    def to_statespace(self):
        """The linearisation as a python-control ``StateSpace`` (outputs = performance outputs)."""
        import control

        return control.ss(
            self.A, self.B, self.H, np.zeros((self.p, self.m)),
            states=[s.name for s in self.states],
            inputs=[s.name for s in self.inputs],
            outputs=[s.name for s in self.outputs],
            name=self.vehicle_id or self.vehicle,
        )

    def to_dict(self) -> dict:
        """JSON-ready dict (keys of ``fleet model --json``)."""
        return {
            "vehicle": self.vehicle,
            "states": [s.name for s in self.states],
            "inputs": [s.name for s in self.inputs],
            "outputs": [s.name for s in self.outputs],
            "units": {
                "states": [s.unit for s in self.states],
                "inputs": [s.unit for s in self.inputs],
                "outputs": [s.unit for s in self.outputs],
            },
            "params": self.params,
            "x0": self.x0.tolist(),
            "u0": self.u0.tolist(),
            "A": self.A.tolist(),
            "B": self.B.tolist(),
            "H": self.H.tolist(),
        }


#: batch loops over the instances of one type, generated per type (numba cannot cache functions
#: that take compiled functions as arguments, so the type's kernels are module globals here)
_BATCH_SOURCE = '''\
"""Batch kernels of vehicle type {name!r} (generated by vehicles.base; do not edit)."""
# depends on {path} sha256:{digest}
import numba
import numpy as np

from {module} import {qualname} as _vtype

_rhs = _vtype.rhs
_jac = _vtype.jac


@numba.njit(cache=True)
def batch_rhs(x, u, P):
    out = np.empty_like(x)
    for i in range(x.shape[0]):
        _rhs(x[i], u[i], P[i], out[i])
    return out


@numba.njit(cache=True)
def batch_jac(x, u, P):
    N, n = x.shape
    A = np.zeros((N, n, n))
    B = np.zeros((N, n, u.shape[1]))
    for i in range(N):
        _jac(x[i], u[i], P[i], A[i], B[i])
    return A, B
'''


def _interpreted(kernel: Callable, _patched: dict[int, dict] | None = None) -> Callable:
    """The Python source of a numba kernel (its ``py_func``), calling the Python sources of the kernels it
    calls (their module globals copied with every compiled function replaced likewise), so that running
    it never starts numba's compiler."""
    memo = {} if _patched is None else _patched
    py = getattr(kernel, "py_func", kernel)
    g = py.__globals__
    patched = memo.get(id(g))
    if patched is None:
        patched = memo[id(g)] = dict(g)
        for name, value in g.items():
            if callable(value) and hasattr(value, "py_func") and value is not kernel:
                patched[name] = _interpreted(value, memo)
    return types.FunctionType(py.__code__, patched, py.__name__, py.__defaults__, py.__closure__)


class VehicleType(ABC):
    """A kind of helicopter: signals, parameters, dynamics, trim and linearisation.

    Subclasses set the class attributes and implement :meth:`trim`,
    :meth:`input_limits` and :meth:`check_physical`; ``rhs`` and ``jac`` are
    numba-compiled per-instance kernels (see module docstring).
    """

    name: ClassVar[str]
    description: ClassVar[str]
    states: ClassVar[tuple[Signal, ...]]
    inputs: ClassVar[tuple[Signal, ...]]
    outputs: ClassVar[tuple[Signal, ...]]
    parameters: ClassVar[tuple[ParamSpec, ...]]
    default_param_set: ClassVar[str]
    #: indices into the state of the performance outputs (z = x[output_states])
    output_states: ClassVar[tuple[int, ...]]
    #: indices of states that are angles read by encoders (quantisation applies)
    angle_states: ClassVar[tuple[int, ...]] = ()
    #: rate state -> the state it is the time derivative of (``plant.rates: difference`` measures the
    #: former as the backward difference of the latter); a type without it cannot use that option
    rate_of: ClassVar[Mapping[int, int]] = {}
    #: (position index, velocity index) of the axis that may carry truth-plant friction, or None
    friction_axis: ClassVar[tuple[int, int] | None] = None
    rhs: ClassVar[Callable]
    jac: ClassVar[Callable]
    #: inline parameter sets, name -> {parameter: value}; shipped YAML files (vehicles/data/NAME.yaml,
    #: NAME starting with the type's name) are found without being listed here
    param_sets: ClassVar[Mapping[str, Mapping[str, float]]] = {}
    #: the rig's safety supervisor defaults (keys of fleet.bus.safety.SafetyConfig, display units);
    #: a rig configuration's ``safety`` section overrides them
    safety_defaults: ClassVar[Mapping[str, Any]] = {}
    #: display units: SI unit -> (factor, display unit), value_display = factor * value_si
    display_units: ClassVar[Mapping[str, tuple[float, str]]] = DEFAULT_DISPLAY
    #: outputs whose figures show absolute values (the trim state added back to the deviation), as
    #: the type's paper plots them (e.g. Pallett & Ahmad's stand altitude 0.75 -> 1.20 m)
    absolute_outputs: ClassVar[tuple[str, ...]] = ()
    #: the input whose feedback a structured pole placement restricts to chosen states
    #: (``throttle_states`` of :func:`designs.pole_placement.pole_placement_gain`), or None
    throttle_input: ClassVar[str | None] = None

    # ------------------------------------------------------------------ sizes
    @property
    def n(self) -> int:
        return len(self.states)

    @property
    def m(self) -> int:
        return len(self.inputs)

    @property
    def p(self) -> int:
        return len(self.outputs)

    @property
    def param_names(self) -> tuple[str, ...]:
        return tuple(s.name for s in self.parameters)

    def output_matrix(self) -> np.ndarray:
        """H (p x n) with z = H x."""
        H = np.zeros((self.p, self.n))
        for row, col in enumerate(self.output_states):
            H[row, col] = 1.0
        return H

    # ------------------------------------------------------------- parameters
    def make_params(self, rows: Sequence[Mapping[str, float]], where: Sequence[str] | None = None) -> ParamArray:
        """Build and validate a :class:`ParamArray` from one mapping per instance.

        ``where[i]`` names instance i in error messages (e.g. ``fleet[2].params``).
        Missing, unknown, non-finite and physically impossible values are refused.
        """
        where = list(where) if where is not None else [f"{self.name}[{i}]" for i in range(len(rows))]
        names = self.param_names
        values = np.empty((len(rows), len(names)))
        for i, row in enumerate(rows):
            unknown = sorted(set(row) - set(names))
            if unknown:
                raise ModelError(f"{where[i]}.{unknown[0]}: unknown parameter of {self.name}; known: {', '.join(names)}")
            for k, spec in enumerate(self.parameters):
                if spec.name not in row:
                    raise ModelError(f"{where[i]}.{spec.name}: missing parameter of {self.name} ({spec.description}, {spec.unit})")
                raw = row[spec.name]
                try:
                    value = float(raw)
                except (TypeError, ValueError):
                    raise ModelError(f"{where[i]}.{spec.name}: must be a number, got {raw!r}") from None
                problem = spec.check(value)
                if problem:
                    raise ModelError(f"{where[i]}.{spec.name}: {problem}")
                values[i, k] = value
        params = ParamArray(names, values)
        for i, item, message in self.check_physical(params):
            raise ModelError(f"{where[i]}.{item}: {message}")
        return params

    @abstractmethod
    def check_physical(self, params: ParamArray) -> list[tuple[int, str, str]]:
        """Cross-parameter feasibility checks: list of (instance, parameter, message)."""

    # --------------------------------------------------------------- dynamics
    def _check_shapes(self, x: np.ndarray, u: np.ndarray, params: ParamArray) -> tuple[np.ndarray, np.ndarray]:
        x = np.ascontiguousarray(np.asarray(x, dtype=float))
        u = np.ascontiguousarray(np.asarray(u, dtype=float))
        N = len(params)
        if x.shape != (N, self.n):
            raise ModelError(f"{self.name}: state array must have shape ({N}, {self.n}) "
                             f"[{', '.join(s.name for s in self.states)}], got {x.shape}")
        if u.shape != (N, self.m):
            raise ModelError(f"{self.name}: input array must have shape ({N}, {self.m}) "
                             f"[{', '.join(s.name for s in self.inputs)}], got {u.shape}")
        if params.names != self.param_names:
            raise ModelError(f"{self.name}: parameters {params.names} do not belong to this type")
        return x, u

    def f(self, x: np.ndarray, u: np.ndarray, params: ParamArray) -> np.ndarray:
        """Nonlinear dynamics ``x' = f(x, u)`` of N instances at once (compiled ``rhs``).

        Parameters
        ----------
        x : ndarray, shape (N, n)
            Absolute states in SI units (rad, rad/s, m, ...), one row per instance.
        u : ndarray, shape (N, m)
            Absolute inputs in the inputs' units (V for ``tandem3dof``).
        params : ParamArray
            The N instances' parameters (:func:`vehicles.instance_params`).

        Returns
        -------
        ndarray, shape (N, n)
            The state derivatives, SI units per s.

        Raises
        ------
        ModelError
            Arrays of the wrong shape, or parameters of another type.

        Examples
        --------
        >>> import numpy as np, vehicles
        >>> vt = vehicles.get_type("tandem3dof")
        >>> params = vehicles.default_params(vt, 2)
        >>> x0, u0 = vt.trim(params)
        >>> bool(np.abs(vt.f(x0, u0, params)).max() < 1e-12)   # the trim is an equilibrium
        True
        """
        x, u = self._check_shapes(x, u, params)
        return self._batch_kernels().batch_rhs(x, u, params.values)

    def jacobians(self, x: np.ndarray, u: np.ndarray, params: ParamArray) -> tuple[np.ndarray, np.ndarray]:
        """Analytic Jacobians of :meth:`f` at N points (compiled ``jac``).

        Parameters
        ----------
        x : ndarray, shape (N, n)
            Absolute states, SI units.
        u : ndarray, shape (N, m)
            Absolute inputs, the inputs' units.
        params : ParamArray
            The N instances' parameters.

        Returns
        -------
        A : ndarray, shape (N, n, n)
            df/dx, 1/s (or the states' units per s per state unit).
        B : ndarray, shape (N, n, m)
            df/du, the states' units per s per input unit.

        Examples
        --------
        >>> import vehicles
        >>> vt = vehicles.get_type("tandem3dof")
        >>> params = vehicles.default_params(vt)
        >>> A, B = vt.jacobians(*vt.trim(params), params)
        >>> A.shape, B.shape
        ((1, 6, 6), (1, 6, 2))
        """
        x, u = self._check_shapes(x, u, params)
        return self._batch_kernels().batch_jac(x, u, params.values)

    def _jacobians_interpreted(self, x: np.ndarray, u: np.ndarray, params: ParamArray) -> tuple[np.ndarray, np.ndarray]:
        """:meth:`jacobians` for a few points (a fleet's trims) by running the ``jac`` kernel's own Python
        source: the same IEEE operations (tests/test_vehicles_common.py checks bit equality with the
        compiled kernel), without starting numba's compiler, which costs a process about half a second."""
        x, u = self._check_shapes(x, u, params)
        jac = _interpreted(type(self).jac)
        A = np.zeros((len(params), self.n, self.n))
        B = np.zeros((len(params), self.n, self.m))
        for i in range(len(params)):
            jac(x[i], u[i], params.values[i], A[i], B[i])
        return A, B

    def _batch_kernels(self):
        """The generated, disk-cached module holding ``batch_rhs`` and ``batch_jac`` of this type."""
        cls = type(self)
        kernels = cls.__dict__.get("_batch_module")
        if kernels is None:
            path = sys.modules[cls.__module__].__file__
            source = _BATCH_SOURCE.format(name=self.name, module=cls.__module__, qualname=cls.__qualname__,
                                          path=path, digest=file_digest(path))
            kernels = load_generated(f"batch_{self.name}", source)
            cls._batch_module = kernels
        return kernels

    @abstractmethod
    def trim(self, params: ParamArray) -> tuple[np.ndarray, np.ndarray]:
        """Operating point of N instances with ``f(x0, u0) = 0``: the hover deviations are measured from.

        Parameters
        ----------
        params : ParamArray
            The N instances' parameters.

        Returns
        -------
        x0 : ndarray, shape (N, n)
            Trim states, SI units.
        u0 : ndarray, shape (N, m)
            Trim inputs, the inputs' units.

        Examples
        --------
        >>> import vehicles
        >>> vt = vehicles.get_type("tandem3dof")
        >>> x0, u0 = vt.trim(vehicles.default_params(vt))
        >>> u0.round(4).tolist()                  # V per motor at hover, Liu & Nowotny Table 1
        [[0.6887, 0.6887]]
        """

    @abstractmethod
    def input_limits(self, params: ParamArray) -> tuple[np.ndarray, np.ndarray]:
        """Actuator limits of N instances.

        Parameters
        ----------
        params : ParamArray
            The N instances' parameters.

        Returns
        -------
        lower, upper : ndarray, shape (N, m)
            The inputs' limits in the inputs' units (V for ``tandem3dof``).

        Examples
        --------
        >>> import vehicles
        >>> vt = vehicles.get_type("tandem3dof")
        >>> lo, hi = vt.input_limits(vehicles.default_params(vt))
        >>> lo.tolist(), hi.tolist()
        ([[-5.0, -5.0]], [[5.0, 5.0]])
        """

    def friction_inertia(self, params: ParamArray) -> np.ndarray:
        """Inertia about :attr:`friction_axis` (kg m^2 or kg), used to turn friction torques into accelerations."""
        raise ModelError(f"{self.name} has no friction axis")

    def linearise(self, params: ParamArray, ids: Sequence[str] | None = None) -> list[LinearModel]:
        """Analytic linearisation at the trim of every instance (deviation variables).

        ``dx' = A dx + B du``, ``dz = H dx`` with ``dx = x - x0``, ``du = u - u0``.

        Parameters
        ----------
        params : ParamArray
            The N instances' parameters.
        ids : sequence of str, optional
            The instances' vehicle ids (default ``<type>1``, ``<type>2``, ...).

        Returns
        -------
        list of LinearModel
            One per instance: ``A`` (n x n), ``B`` (n x m), ``H`` (p x n), the trim ``x0``, ``u0``
            and the signals with their SI units.

        Examples
        --------
        >>> import vehicles
        >>> vt = vehicles.get_type("tandem3dof")
        >>> (model,) = vt.linearise(vehicles.default_params(vt), ids=["heli1"])
        >>> round(float(model.B[3, 0]), 3)       # elevation acceleration per volt, Table 2: 0.398
        0.398
        """
        x0, u0 = self.trim(params)
        A, B = self._jacobians_interpreted(x0, u0, params)
        A, B = A + 0.0, B + 0.0  # no negative zeros in printed matrices
        H = self.output_matrix()
        ids = list(ids) if ids is not None else [f"{self.name}{i + 1}" for i in range(len(params))]
        return [
            LinearModel(self.name, self.states, self.inputs, self.outputs, x0[i], u0[i], A[i], B[i], H.copy(),
                        params.row(i), ids[i])
            for i in range(len(params))
        ]
