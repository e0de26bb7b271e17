"""Stand-in for Quanser's ``quanser.hardware`` (tests only): the HIL API of Quanser's Python binding,
talking to a stand-in board process (:mod:`quanser.board`) at the Unix socket named by the environment
variable ``HELILAB_STANDIN_BOARD``.

As strict as the real binding (``quanser/hardware/hil.py``, cffi):

* array arguments go through ``ffi.from_buffer("t_uint32[]" / "t_int32[]" / "t_double[]", buffer)``:
  anything without the buffer protocol (a list) is a ``TypeError``, and the bytes are reinterpreted as
  the C type whatever the array's dtype (float64 counts read back as garbage, as on a real board);
  a buffer with fewer elements than the channel count is refused here (C would read or write past it);
* ``t_uint32`` arguments (channel and sample counts) are range-checked as cffi does: ``OverflowError``
  outside 0 .. 2**32 - 1, ``TypeError`` for a float;
* ``HIL.INFINITE`` is 0x7fffffff; a failing call raises :class:`HILError` with the negative
  ``error_code`` and ``get_error_message()``;
* ``HIL(card_type, card_identifier)`` opens at once; ``watchdog_reload`` returns True or False.
"""

from __future__ import annotations

import os
import threading
from multiprocessing.connection import Client

from .. import board as _board


class HILError(Exception):
    """A HIL call that failed (quanser.hardware.HILError, a quanser.common.GenericError)."""

    def __init__(self, error_code: int):
        super().__init__(error_code)
        self.error_code = error_code

    def get_error_message(self, locale=None, buffer_size=-1) -> str:
        return _board.message(self.error_code)


class Clock:
    SYSTEM_CLOCK_1 = -1
    HARDWARE_CLOCK_0 = 0


class DigitalState:
    LOW, HIGH, TRISTATE, NO_CHANGE = 0, 1, 2, 3


class IntegerProperty:
    NUMBER_OF_ENCODER_INPUTS = 17
    NUMBER_OF_ANALOG_OUTPUTS = 20
    NUMBER_OF_DIGITAL_OUTPUTS = 22


_TYPES = {"t_uint32[]": "I", "t_int32[]": "i", "t_double[]": "d", "t_int[]": "i", "t_digital_state[]": "i"}


def _uint32(value) -> int:
    if not isinstance(value, int):
        raise TypeError(f"an integer is required for a t_uint32 argument, got {type(value).__name__}")
    if not 0 <= value <= 0xFFFFFFFF:
        raise OverflowError(f"integer {value} does not fit 't_uint32'")
    return value


def _int32(value) -> int:
    if not isinstance(value, int):
        raise TypeError(f"an integer is required for a t_int32 argument, got {type(value).__name__}")
    if not -(2**31) <= value < 2**31:
        raise OverflowError(f"integer {value} does not fit 't_int32'")
    return value


def _view(ctype: str, buffer, n: int, writable: bool = False) -> memoryview:
    """``ffi.from_buffer(ctype, buffer)``: the raw bytes seen as ``n`` items of the C type."""
    try:
        raw = memoryview(buffer).cast("B")
    except TypeError:
        raise TypeError(f"from_buffer() cannot return the address of a {type(buffer).__name__} object "
                        "(it needs the buffer protocol: array.array or a numpy array)") from None
    if writable and raw.readonly:
        raise TypeError("from_buffer() of a read-only buffer for an output array")
    items = raw.cast(_TYPES[ctype])
    if len(items) < n:
        raise ValueError(f"buffer of {len(items)} {ctype[:-2]} for {n} values (a real board would go past its end)")
    return items


class HIL:
    INFINITE = 0x7FFFFFFF

    def __init__(self, card_type=None, card_identifier="0"):
        self._conn = None
        self._token = None
        self._threads = threading.local()  # a connection per thread (a task read blocks only its thread)
        self._others: list = []
        if card_type is not None:
            self.open(card_type, card_identifier)

    def _link(self):
        if threading.current_thread() is self._opener:
            return self._conn
        conn = getattr(self._threads, "conn", None)
        if conn is None:
            conn = self._threads.conn = _connect()
            self._others.append(conn)
            conn.send(("attach", (self._token,)))
            conn.recv()
        return conn

    def _call(self, name: str, *args):
        if self._conn is None:
            raise HILError(-4)
        conn = self._link()
        conn.send((name, args))
        status, value = conn.recv()
        if status == "error":
            raise HILError(value)
        return value

    def open(self, card_type, card_identifier="0"):
        self._conn, self._opener = _connect(), threading.current_thread()
        try:
            self._token = self._call("open", str(card_type), str(card_identifier))
        except HILError:
            self._conn.close()
            self._conn = None
            raise

    def is_valid(self) -> bool:
        return self._conn is not None

    def close(self):
        if self._conn is None:
            return
        self._call("close")
        for conn in [self._conn, *self._others]:
            conn.close()
        self._conn, self._others = None, []

    # ------------------------------------------------------------ immediate I/O
    def get_integer_property(self, properties, num_properties, buffer):
        n = _uint32(num_properties)
        out = _view("t_int[]", buffer, n, writable=True)
        for i, v in enumerate(self._call("get_integer_property", list(_view("t_int[]", properties, n)[:n]))):
            out[i] = v

    def read_encoder(self, channels, num_channels, buffer):
        n = _uint32(num_channels)
        out = _view("t_int32[]", buffer, n, writable=True)
        for i, v in enumerate(self._call("read_encoder", list(_view("t_uint32[]", channels, n)[:n]))):
            out[i] = v

    def set_encoder_counts(self, channels, num_channels, counts):
        n = _uint32(num_channels)
        self._call("set_encoder_counts", list(_view("t_uint32[]", channels, n)[:n]), list(_view("t_int32[]", counts, n)[:n]))

    def write_analog(self, channels, num_channels, buffer):
        n = _uint32(num_channels)
        self._call("write_analog", list(_view("t_uint32[]", channels, n)[:n]), list(_view("t_double[]", buffer, n)[:n]))

    # ------------------------------------------------------------ tasks
    def task_create_encoder_reader(self, samples_in_buffer, channels, num_channels):
        n = _uint32(num_channels)
        handle = self._call("task_create_encoder_reader", _uint32(samples_in_buffer),
                            list(_view("t_uint32[]", channels, n)[:n]))
        return _Task(handle, n)

    def task_start(self, task, clock, frequency, num_samples):
        self._call("task_start", task.handle, _int32(clock), float(frequency), _uint32(num_samples))

    def task_read_encoder(self, task, num_samples, buffer):
        k = _uint32(num_samples)
        out = _view("t_int32[]", buffer, k * task.channels, writable=True)
        values = self._call("task_read_encoder", task.handle, k)
        for i, v in enumerate(values):
            out[i] = v
        return len(values) // task.channels

    def task_stop(self, task):
        self._call("task_stop", task.handle)

    def task_delete(self, task):
        self._call("task_delete", task.handle)

    # ------------------------------------------------------------ watchdog
    def watchdog_set_analog_expiration_state(self, channels, num_channels, voltages):
        n = _uint32(num_channels)
        self._call("watchdog_set_analog_expiration_state", list(_view("t_uint32[]", channels, n)[:n]),
                   list(_view("t_double[]", voltages, n)[:n]))

    def watchdog_set_digital_expiration_state(self, channels, num_channels, states):
        n = _uint32(num_channels)
        self._call("watchdog_set_digital_expiration_state", list(_view("t_uint32[]", channels, n)[:n]),
                   list(_view("t_digital_state[]", states, n)[:n]))

    def watchdog_start(self, timeout):
        self._call("watchdog_start", float(timeout))

    def watchdog_stop(self):
        self._call("watchdog_stop")

    def watchdog_reload(self) -> bool:
        return bool(self._call("watchdog_reload"))

    def watchdog_is_expired(self) -> bool:
        return bool(self._call("watchdog_is_expired"))

    def watchdog_clear(self):
        self._call("watchdog_clear")


def _connect():
    return Client(os.environ["HELILAB_STANDIN_BOARD"], family="AF_UNIX", authkey=_board.AUTHKEY)


class _Task:
    """A task handle (the binding's ``t_task *``)."""

    def __init__(self, handle: int, channels: int):
        self.handle, self.channels = handle, channels
