"""The simulator's vehicle dispatch and the controller's law dispatch, generated from the registries.

``vehicle_deriv(code, ...)`` calls the ``rhs`` kernel of the vehicle type with dynamics code
``code``: 1, 2, ... are the registered types in registry order (:func:`vehicles.type_names`); 0, the
linear design model (:data:`fleet.sim.kernels.LINEAR`), is not dispatched (``fleet_deriv`` writes it out). ``law_kernel(code, ctrl, i,
...)`` calls the kernel of the control law with code ``code`` (:func:`fleet.laws.law_codes`; 0, the
matrix law, has none). Adding a vehicle type or a law therefore needs no edit here. The
dispatchers and the functions that call them (source: :mod:`fleet.sim.plant_template`) are
written into a module of the kernel cache (:mod:`vehicles.codecache`) named by the hash of its
text, which records the files it depends on (this template, :mod:`fleet.sim.kernels`, every
type's module and every law kernel's module) with their hashes: numba's ``cache=True`` then
works as for any module, a second run compiles nothing, and editing a vehicle model or a law
kernel gives a fresh module instead of a stale cache.
"""

from __future__ import annotations

import ast
import sys
from importlib import import_module
from pathlib import Path
from types import ModuleType
from typing import Sequence

import vehicles
from vehicles.codecache import file_digest, load_generated

from . import kernels
from ..laws import law_codes, laws

TEMPLATE = Path(__file__).with_name("plant_template.py")
#: the lines of the template replaced by the generated dispatchers
MARKER = "# {vehicle_deriv}: fleet.sim.dispatch puts the generated dispatcher here\n"
LAW_MARKER = "# {law_kernel}: fleet.sim.dispatch puts the generated dispatcher here\n"

_loaded: dict[tuple, ModuleType] = {}


def kernel_codes() -> dict[str, int]:
    """Dynamics code of every registered vehicle type (``"linear"``: 0, then registry order)."""
    return {"linear": 0, **{name: k for k, name in enumerate(vehicles.type_names(), start=1)}}


def plant_kernels() -> ModuleType:
    """The compiled tick functions for the registered vehicle types and laws: ``plant_advance``,
    ``control_step``, ``control_tick``, ``simulate_ticks``, ... (:mod:`fleet.sim.plant_template`)."""
    types = vehicles.registered_types()
    kernel_laws = law_kernels()
    key = (tuple(t.name for t in types), tuple(kernel_laws.items()))
    module = _loaded.get(key)
    if module is None:
        module = _loaded[key] = load_generated("plant", dispatch_source(types, kernel_laws))
    return module


def kernels_cold() -> bool:
    """Whether the simulator's tick loop (``simulate_ticks``) is not in numba's cache yet, so its first call
    compiles it (a fresh install, or a vehicle model or law kernel edited since); False when unknown."""
    try:
        return not Path(plant_kernels().simulate_ticks._cache._cache_file._index_path).is_file()
    except (AttributeError, OSError):  # numba's cache layout is internal: without it, no note
        return False


def law_kernels() -> dict[int, str]:
    """Law code -> ``"module:function"`` of its kernel, for every registered law with one."""
    known = laws()
    return {code: known[name].kernel for name, code in law_codes().items()}


def dispatch_source(types: Sequence[vehicles.VehicleType], kernel_laws: dict[int, str] | None = None) -> str:
    """Python source of the plant module for ``types`` (in code order, codes from 1) and the law kernels
    ``kernel_laws`` (code -> "module:function"; default: the registered ones)."""
    kernel_laws = law_kernels() if kernel_laws is None else kernel_laws
    template = TEMPLATE.read_text()
    for marker in (MARKER, LAW_MARKER):
        if marker not in template:
            raise RuntimeError(f"{TEMPLATE}: marker line {marker.strip()!r} missing")
    docstring_end = ast.parse(template).body[0].end_lineno  # the template's docstring is not the module's
    template = "".join(template.splitlines(keepends=True)[docstring_end:])
    stamps = [f"# depends on {kernels.__file__} sha256:{file_digest(kernels.__file__)}"]
    imports = []
    kernels_of = []
    branches = []
    for code, vtype in enumerate(types, start=1):
        cls = type(vtype)
        path = sys.modules[cls.__module__].__file__
        stamps.append(f"# depends on {path} sha256:{file_digest(path)} (type {vtype.name!r}, code {code})")
        imports.append(f"from {cls.__module__} import {cls.__qualname__} as _type_{code}")
        kernels_of.append(f"_rhs_{code} = _type_{code}.rhs")
        branches += [f"    {'if' if not branches else 'elif'} code == {code}:  # {vtype.name}", f"        _rhs_{code}(x, u, P, dx)"]
    law_branches = []
    for code, target in sorted(kernel_laws.items()):
        module, function = target.split(":")
        path = import_module(module).__file__
        stamps.append(f"# depends on {path} sha256:{file_digest(path)} (law kernel {target}, code {code})")
        imports.append(f"from {module} import {function} as _law_{code}")
        law_branches += [f"    {'if' if not law_branches else 'elif'} code == {code}:  # {target}",
                         f"        _law_{code}(ctrl, i, Y, c, Ts, u)"]
    names = ", ".join(f"{code} {t.name}" for code, t in enumerate(types, start=1))
    docstring = f'"""Tick kernels for the vehicle types {names} (generated by fleet.sim.dispatch; do not edit)."""\n'
    generated = "\n".join([
        *stamps, *imports, "", *kernels_of, "", "",
        '@numba.njit(cache=True, error_model="numpy", inline="always")',
        "def vehicle_deriv(code, x, u, P, dx):",
        '    """x\' of one vehicle (x, u, dx: its slices; P: its parameter row), by dynamics code."""',
        *(branches or ["    pass"])])
    law_dispatch = "\n".join([
        '@numba.njit(cache=True, error_model="numpy")',
        "def law_kernel(code, ctrl, i, Y, c, Ts, u):",
        '    """Vehicle i\'s inputs from the kernel of the law with code ``code`` (fleet.laws.law_codes)."""',
        *(law_branches or ["    pass"])])
    return docstring + template.replace(MARKER, generated + "\n").replace(LAW_MARKER, law_dispatch + "\n")
