"""Exceptions raised by :mod:`designs`."""

from __future__ import annotations

from vehicles.errors import UserError


class DesignError(UserError, ValueError):
    """Bad input to a design, or a design that cannot be computed: the message names the item."""


class CostOrderingError(RuntimeError):
    """The optimality ordering J_centralized <= J_decentralized <= J_serial is violated.

    This is never the user's fault: it means a solver returned a wrong answer.
    """
