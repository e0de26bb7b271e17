"""Who tracks whom: the command each vehicle follows.

Vehicle ``i`` (0-based; the paper's helicopter ``i + 1``) follows the command

    c_i = w_i0 S_i0 r + sum_j W_ij S_ij z_j,        e_i = c_i - z_i

where ``r`` is the reference, ``z_j`` the performance output of vehicle ``j``, ``W`` are
scalar weights and ``S`` optional per-output diagonal scalings (length-p vectors, default
ones). The serial chain of Liu & Nowotny (eq 36) is ``e_0 = r - z_0``, ``e_i = z_{i-1} - z_i``.

Weight rule: by default the weights of each vehicle (reference included) sum to 1, so the
command is a weighted average of its sources and, with unit scales, "every output equals
a constant reference" is an equilibrium. ``unit_sum=False`` lifts the rule (weights must
still be finite and non-zero).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Iterable, Sequence

import numpy as np

from .errors import DesignError

#: tolerance of the unit-sum rule on each vehicle's weights
WEIGHT_SUM_TOL = 1e-9


@dataclass(frozen=True)
class Edge:
    """Vehicle ``follower`` tracks ``leader`` (a vehicle index, or None for the reference r)."""

    follower: int
    leader: int | None
    weight: float = 1.0
    scale: tuple[float, ...] | None = None

    def source(self) -> str:
        return "r" if self.leader is None else f"z_{self.leader}"


EdgeLike = Edge | Sequence


class Topology:
    """A validated tracking graph over ``n_vehicles`` vehicles; see the module docstring."""

    def __init__(self, n_vehicles: int, edges: Iterable[EdgeLike], unit_sum: bool = True,
                 names: Sequence[str] | None = None):
        if not isinstance(n_vehicles, (int, np.integer)) or n_vehicles < 1:
            raise DesignError(f"topology: number of vehicles must be a positive integer, got {n_vehicles!r}")
        self.n_vehicles = int(n_vehicles)
        self.unit_sum = unit_sum
        self.names = tuple(names) if names is not None else tuple(f"vehicle {i}" for i in range(self.n_vehicles))
        self.edges = tuple(_as_edge(e, self.n_vehicles) for e in edges)
        self._validate()

    # ----------------------------------------------------------- constructors
    @classmethod
    def serial_chain(cls, n_vehicles: int) -> "Topology":
        """The serial chain of paper eq 36: vehicle 0 tracks r, vehicle i tracks vehicle i - 1.

        Parameters
        ----------
        n_vehicles : int
            Number of vehicles N.

        Returns
        -------
        Topology
            Tracking errors ``e_0 = r - z_0`` and ``e_i = z_{i-1} - z_i``.

        Examples
        --------
        >>> from designs import Topology
        >>> Topology.serial_chain(3)
        Topology(e_0 = r - z_0; e_1 = z_0 - z_1; e_2 = z_1 - z_2)
        """
        return cls(n_vehicles, [Edge(0, None)] + [Edge(i, i - 1) for i in range(1, n_vehicles)])

    @classmethod
    def leader_follower(cls, n_vehicles: int) -> "Topology":
        """Leader and followers: vehicle 0 tracks r, every other vehicle tracks vehicle 0.

        Parameters
        ----------
        n_vehicles : int
            Number of vehicles N.

        Returns
        -------
        Topology
            Tracking errors ``e_0 = r - z_0`` and ``e_i = z_0 - z_i``.

        Examples
        --------
        >>> from designs import Topology
        >>> Topology.leader_follower(3)
        Topology(e_0 = r - z_0; e_1 = z_0 - z_1; e_2 = z_0 - z_2)
        """
        return cls(n_vehicles, [Edge(0, None)] + [Edge(i, 0) for i in range(1, n_vehicles)])

    @classmethod
    def from_edges(cls, n_vehicles: int, edges: Iterable[EdgeLike], unit_sum: bool = True,
                   names: Sequence[str] | None = None) -> "Topology":
        """A general directed tracking graph.

        Parameters
        ----------
        n_vehicles : int
            Number of vehicles N.
        edges : iterable of Edge or tuple
            ``(follower, leader_or_None[, weight[, scale]])`` or :class:`Edge`: the follower's
            command gets ``weight * diag(scale) z_leader`` (or ``r`` for None); ``scale`` has one
            factor per performance output (e.g. metres of altitude per radian of elevation).
        unit_sum : bool, optional
            Require each vehicle's weights to sum to 1 (default True).
        names : sequence of str, optional
            Vehicle names for error messages (default ``vehicle 0``, ...).

        Returns
        -------
        Topology
            The validated graph: every vehicle reached from the reference, no duplicate edge.

        Raises
        ------
        DesignError
            An invalid graph, naming the vehicle.

        Examples
        --------
        >>> from designs import Topology
        >>> Topology.from_edges(3, [(0, None), (1, 0, 0.5), (1, 2, 0.5), (2, 0)])
        Topology(e_0 = r - z_0; e_1 = 0.5 z_0 + 0.5 z_2 - z_1; e_2 = z_0 - z_2)
        """
        return cls(n_vehicles, edges, unit_sum, names)

    # ---------------------------------------------------------------- queries
    def sources(self, i: int) -> tuple[Edge, ...]:
        """The edges into vehicle ``i`` (what its command is made of)."""
        return tuple(e for e in self.edges if e.follower == i)

    def predecessors(self, i: int) -> tuple[int, ...]:
        """Indices of the vehicles whose outputs enter the command of vehicle ``i``."""
        return tuple(e.leader for e in self.sources(i) if e.leader is not None)

    def tracks_reference(self, i: int) -> bool:
        return any(e.leader is None for e in self.sources(i))

    def command_matrices(self, p: int) -> tuple[np.ndarray, np.ndarray]:
        """``(Gr, Gz)`` with stacked commands ``c = Gr r + Gz z``; shapes ``(N p, p)`` and ``(N p, N p)``."""
        N = self.n_vehicles
        Gr, Gz = np.zeros((N * p, p)), np.zeros((N * p, N * p))
        for e in self.edges:
            if e.scale is not None and len(e.scale) != p:
                raise DesignError(f"topology edge {e.follower} <- {e.source()}: scale has {len(e.scale)} entries, "
                                  f"the vehicles have p = {p} performance outputs")
            block = e.weight * np.diag(np.ones(p) if e.scale is None else np.asarray(e.scale, dtype=float))
            rows = slice(e.follower * p, (e.follower + 1) * p)
            if e.leader is None:
                Gr[rows] += block
            else:
                Gz[rows, e.leader * p:(e.leader + 1) * p] += block
        return Gr, Gz

    def __repr__(self) -> str:
        terms = []
        for i in range(self.n_vehicles):
            parts = [f"{e.weight:g} {e.source()}" if e.weight != 1 else e.source() for e in self.sources(i)]
            terms.append(f"e_{i} = {' + '.join(parts)} - z_{i}")
        return f"Topology({'; '.join(terms)})"

    # ------------------------------------------------------------- validation
    def _validate(self) -> None:
        seen: set[tuple[int, int | None]] = set()
        name = self.names
        for e in self.edges:
            edge = f"{name[e.follower]} <- {'r' if e.leader is None else name[e.leader]}"
            if e.leader == e.follower:
                raise DesignError(f"topology: edge {edge}: a vehicle cannot track itself")
            if (e.follower, e.leader) in seen:
                raise DesignError(f"topology: edge {edge} is given twice")
            seen.add((e.follower, e.leader))
        for i in range(self.n_vehicles):
            incoming = self.sources(i)
            if not incoming:
                raise DesignError(f"topology: {name[i]} has no source (tracks neither r nor another vehicle)")
            total = sum(e.weight for e in incoming)
            if self.unit_sum and abs(total - 1.0) > WEIGHT_SUM_TOL:
                raise DesignError(f"topology: weights of {name[i]} sum to {total:g}, must sum to 1 "
                                  "(pass unit_sum=False to allow other sums)")
        reached = self._reached_from_reference()
        missing = [name[i] for i in range(self.n_vehicles) if i not in reached]
        if missing:
            raise DesignError(f"topology: {', '.join(missing)} {'is' if len(missing) == 1 else 'are'} not connected "
                              "to the reference r through any chain of leaders")

    def _reached_from_reference(self) -> set[int]:
        reached = {e.follower for e in self.edges if e.leader is None}
        frontier = list(reached)
        while frontier:
            j = frontier.pop()
            for e in self.edges:
                if e.leader == j and e.follower not in reached:
                    reached.add(e.follower)
                    frontier.append(e.follower)
        return reached


def _as_edge(item: EdgeLike, N: int) -> Edge:
    if not isinstance(item, Edge):
        if not 2 <= len(item) <= 4:
            raise DesignError(f"topology edge {item!r}: expected (follower, leader or None[, weight[, scale]])")
        item = Edge(*item)
    for role, index in (("follower", item.follower), ("leader", item.leader)):
        if index is None and role == "leader":
            continue
        if not isinstance(index, (int, np.integer)) or not 0 <= index < N:
            raise DesignError(f"topology edge {item.follower} <- {item.leader}: {role} must be a vehicle index "
                              f"0..{N - 1}, got {index!r}")
    weight = float(item.weight)
    if not np.isfinite(weight) or weight == 0.0:
        raise DesignError(f"topology edge {item.follower} <- {item.source()}: weight must be finite and non-zero, "
                          f"got {item.weight!r}")
    scale = None
    if item.scale is not None:
        scale = tuple(float(s) for s in np.atleast_1d(np.asarray(item.scale, dtype=float)))
        if not all(np.isfinite(scale)):
            raise DesignError(f"topology edge {item.follower} <- {item.source()}: scale must be finite, got {scale}")
    return Edge(int(item.follower), None if item.leader is None else int(item.leader), weight, scale)
