"""The dashboard's emergency stop on the bus: one ABORT on one fleet's abort key.

Every ABORT the dashboard publishes goes through :func:`send_abort`, so its key and encoding
live in one place. Encoding: the supervisor's own (kind CONTROL, payload
``[Control.ABORT, run]``, fleet-wide vehicle index); every rig's and agent's
:class:`~fleet.bus.node.BusNode` sets its abort flag on any ABORT, and the rigs fly their
descent to the safe state.
"""

from __future__ import annotations

import itertools
import threading
import time

import numpy as np
import zenoh

from ..bus.keys import check_name, fleet_key
from ..bus.protocol import Control
from ..wire import FLEET_WIDE, Kind, encode_fields

_seq = itertools.count(1)
_seq_lock = threading.Lock()


def send_abort(session: zenoh.Session, fleet: str, run: int) -> None:
    """Publish ABORT for run number ``run`` on ``helilab/<fleet>/abort`` (reliable, express): the key
    monitors may publish on, which rigs and agents obey and which carries ABORT and nothing else.

    Raises :class:`~fleet.bus.keys.KeyNameError` for a fleet name that is not a key chunk,
    :class:`~fleet.wire.WireError` for a run number the wire cannot carry, and zenoh's
    errors if the session cannot publish.
    """
    key = fleet_key(check_name(fleet, "fleet name"), "abort")  # a concrete fleet, never "*"
    with _seq_lock:
        seq = next(_seq)
    payload = encode_fields(Kind.CONTROL, np.array([Control.ABORT, run], dtype=float), FLEET_WIDE, 0, seq, 0, 0.0,
                            time.time_ns())
    session.put(key, payload, congestion_control=zenoh.CongestionControl.BLOCK, express=True)
