"""Stacking the kernels' records of several fleets into the record of one big fleet, field by field.

A batch of runs (:mod:`fleet.sweep.batch`) flies as one fleet: its plants, controllers and sensors are
the runs' records joined so that run j's indices point into run j's block. Every field of a record
(:data:`fleet.sim.kernels.Plant`, ``Controller``, ``Sensor``) declares its rule where the field is
declared (:func:`record`); :func:`stack` applies them. A rule gets the field of every record and the
offsets of each record's block in the index spaces of :class:`Extent` (the sizes of the records
before it).
"""

from __future__ import annotations

import sys
from collections import namedtuple
from typing import NamedTuple, Sequence

import numpy as np


class Extent(NamedTuple):
    """Sizes of one fleet's index spaces, or (as an offset) of the fleets stacked before one."""

    x: int = 0        # plant states (n_total)
    u: int = 0        # inputs (m_total)
    aug: int = 0      # augmented states [x_i, xi_i] (n_aug)
    vehicle: int = 0  # vehicles (N)
    z: int = 0        # performance outputs, commands and integral states (N p)
    r: int = 0        # reference channels (p)

    def plus(self, other: "Extent") -> "Extent":
        """Field by field sum: the offset of the fleet stacked after ``other``."""
        return Extent(*(a + b for a, b in zip(self, other)))


class Rule:
    """How one field of several records becomes the field of the stacked record."""

    def __call__(self, values: list, offsets: list[Extent]):
        raise NotImplementedError


class Concat(Rule):
    """Joined along ``axis`` (0: one row per vehicle, state, input, ...)."""

    def __init__(self, axis: int = 0):
        self.axis = axis

    def __call__(self, values, offsets):
        return np.concatenate(values, axis=self.axis)


class Same(Rule):
    """Equal in every record (a scalar, or a mutable cursor that starts equal); the stacked one is a copy."""

    def __call__(self, values, offsets):
        first = values[0]
        if any(not np.array_equal(v, first) for v in values[1:]):
            raise ValueError(f"records to stack differ in a field that must be equal: {values}")
        return np.array(first, copy=True) if isinstance(first, np.ndarray) else first


class Offsets(Rule):
    """(k+1,) start offsets (CSR row pointers, vehicles' state offsets): each record's, after the first 0,
    shifted by the totals (last entries) of the records before it."""

    def __call__(self, values, offsets):
        out, total = [values[0][:1]], 0
        for v in values:
            out.append(v[1:] + total)
            total += int(v[-1])
        return np.concatenate(out)


class Index(Rule):
    """Indices into the index space ``space`` (an :class:`Extent` field), shifted by the record's offset
    there; negative entries (-1: none) stay. ``columns``: only these columns of a 2-D field are indices."""

    def __init__(self, space: str, columns: slice | None = None):
        if space not in Extent._fields:
            raise ValueError(f"unknown index space {space!r} (one of {Extent._fields})")
        self.space, self.columns = space, columns

    def __call__(self, values, offsets):
        out = []
        for v, at in zip(values, offsets):
            shift = getattr(at, self.space)
            if self.columns is None:
                out.append(np.where(v >= 0, v + shift, v).astype(v.dtype, copy=False))
            else:
                w = v.copy()
                cols = w[:, self.columns]
                w[:, self.columns] = np.where(cols >= 0, cols + shift, cols)
                out.append(w)
        return np.concatenate(out)


class Padded(Rule):
    """Rows joined, the other axes zero-padded to the widest record (per-vehicle matrices of a mixed fleet)."""

    def __call__(self, values, offsets):
        shape = tuple(max(v.shape[k] for v in values) for k in range(1, values[0].ndim))
        out = np.zeros((sum(v.shape[0] for v in values),) + shape, dtype=np.result_type(*values))
        row = 0
        for v in values:
            out[(slice(row, row + v.shape[0]),) + tuple(slice(0, s) for s in v.shape[1:])] = v
            row += v.shape[0]
        return out


#: the rules most fields use
CONCAT, SAME, OFFSETS, PADDED = Concat(), Same(), Offsets(), Padded()


def record(name: str, fields: Sequence[tuple[str, Rule]]) -> type:
    """A namedtuple type (what the compiled kernels take) whose fields are ``fields`` in order, each
    with its stacking rule (``.stacking``: field -> rule).

    The type belongs to the calling module (as ``namedtuple`` itself would place it), so that it pickles
    by name: numba's on-disk kernel cache keys its entries on the argument types and cannot save or find
    kernels whose record type does not pickle.
    """
    cls = namedtuple(name, [f for f, _ in fields], module=sys._getframe(1).f_globals["__name__"])
    cls.stacking = dict(fields)
    return cls


def stack(records: Sequence, extents: Sequence[Extent]):
    """One record of the records' type whose fleet is the records' fleets in order (``extents[j]``: the
    sizes of record j's fleet). A single record is returned as it is."""
    if len(records) != len(extents) or not records:
        raise ValueError(f"stack: {len(records)} records, {len(extents)} extents")
    if len(records) == 1:
        return records[0]
    cls = type(records[0])
    offsets, at = [], Extent()
    for e in extents:
        offsets.append(at)
        at = at.plus(e)
    return cls(**{f: rule([getattr(r, f) for r in records], offsets) for f, rule in cls.stacking.items()})
