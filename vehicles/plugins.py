"""Registries of named things a lab can add to helilab (vehicle types, control laws, backends, rig
drivers), resolved lazily so that the order in which modules are imported never matters.

A :class:`Registry` knows a name before importing the module that provides it, and imports that
module the first time :meth:`Registry.get` asks for the name. Where the names come from, in this
order (the order of :meth:`Registry.names`):

1. the built-ins given to the registry (name -> module);
2. other packages: entry points of the registry's group (e.g. ``helilab.vehicles``), sorted by
   name, each ``name = "module"``: importing the module registers ``name`` (its
   ``register(...)`` call at the module's top level);
3. the modules listed in the environment variable ``HELILAB_PLUGINS=mod1,mod2``, imported once
   per process on the first use of any registry (so subprocesses started with the same
   environment, such as bus rigs and agents, know the same names; one module may register a
   vehicle type, a law and a backend);
4. any later :meth:`Registry.register` call.

Whoever reads a registry asks it at the moment of use (:meth:`Registry.get`, :meth:`Registry.items`)
and may cache what it derives under :attr:`Registry.generation`, which changes with every
registration. The module lives in ``vehicles``, the lowest layer, so that every layer can use it;
it imports nothing of the project except :mod:`vehicles.errors`.
"""

from __future__ import annotations

import importlib
import os
from typing import Generic, Mapping, TypeVar

from .errors import ModelError

#: environment variable listing plugin modules (comma-separated) imported on first use
PLUGIN_ENV = "HELILAB_PLUGINS"

T = TypeVar("T")

_imported_env: set[str] = set()


def load_environment_plugins() -> None:
    """Import the ``HELILAB_PLUGINS`` modules not imported yet (a failed one is retried next time)."""
    for module in filter(None, (m.strip() for m in os.environ.get(PLUGIN_ENV, "").split(","))):
        if module in _imported_env:
            continue
        _imported_env.add(module)  # also while it imports: its register() calls come back here
        try:
            importlib.import_module(module)
        except ImportError as exc:
            _imported_env.discard(module)
            raise ModelError(f"{PLUGIN_ENV}: cannot import plugin module {module!r}: {exc}") from None


class Registry(Generic[T]):
    """Named items of one kind, loaded on first use from built-ins, entry points and ``HELILAB_PLUGINS``.

    ``kind`` names the items in messages ("vehicle type"), ``group`` is the entry-point group,
    ``builtin`` maps names to the modules that register them, ``error`` is the exception raised
    for an unknown name (a user error: the message lists the known names).
    """

    def __init__(self, kind: str, group: str, builtin: Mapping[str, str], error: type[Exception] = ModelError):
        self.kind, self.group, self.error = kind, group, error
        self._builtin = dict(builtin)
        self._modules: dict[str, str] = {}  # name -> module that registers it: built-ins, then entry points
        self._later: dict[str, str] = {}  # names registered by a register() call, in call order
        self._items: dict[str, T] = {}
        self._loaded = False
        self.generation = 0  #: changes with every registration

    def register(self, name: str, item: T, module: str | None = None) -> T:
        """Add (or replace) ``name``; ``module`` is where it comes from. Returns ``item``.

        Registering loads nothing (a built-in module registers itself while it is imported); the
        name's place in :meth:`names` is that of its built-in or entry point, else after them."""
        self._later.setdefault(name, module or getattr(item, "__module__", "") or "")
        self._items[name] = item
        self.generation += 1
        return item

    def registered(self, name: str) -> T | None:
        """The item called ``name`` if its module was imported already (imports nothing)."""
        return self._items.get(name)

    def names(self) -> tuple[str, ...]:
        """Every known name, in registry order (imports only the ``HELILAB_PLUGINS`` modules)."""
        self._load()
        return tuple(self._modules) + tuple(n for n in self._later if n not in self._modules)

    def get(self, name: str) -> T:
        """The item called ``name``, its module imported on first use; an unknown name raises ``error``."""
        self._load()
        if name in self._items:
            return self._items[name]
        module = self._modules.get(name)
        if module is None:
            raise self.error(f"unknown {self.kind} {name!r}; known: {', '.join(sorted(self.names()))}")
        importlib.import_module(module)
        if name not in self._items:
            raise self.error(f"module {module} did not register the {self.kind} {name!r} (its register() call "
                             "belongs at the module's top level)")
        return self._items[name]

    def items(self) -> dict[str, T]:
        """Every item by name, in registry order (imports every module)."""
        return {name: self.get(name) for name in self.names()}

    def _load(self) -> None:
        if self._loaded:
            return
        self._loaded = True
        for name, module in self._builtin.items():
            self._modules.setdefault(name, module)
        from importlib.metadata import entry_points

        for ep in sorted(entry_points(group=self.group), key=lambda e: e.name):
            self._modules.setdefault(ep.name, ep.module)
        load_environment_plugins()
