"""The coordinated tracker (default): the augmented LQ tracker of the chosen strategy (:mod:`designs`)."""

from __future__ import annotations

from typing import Literal

from ..config.base import Spec
from . import Law, register


class TrackerSpec(Spec):
    """``controller: {type: tracker}``: the gains come from ``design`` (serial, decentralized, centralized)."""

    type: Literal["tracker"] = "tracker"


register(Law("tracker", {"tracker": TrackerSpec}, None))
