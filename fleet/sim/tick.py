"""The sensors (:class:`Sensing`) and the measurement noise (:class:`NoiseStream`) of the control tick.

The tick itself is compiled: **sense** (noise, quantisation, differenced rates, transport delay:
:func:`fleet.sim.kernels.sense` on a :class:`fleet.sim.kernels.Sensor`), **control**
(:func:`fleet.sim.kernels.hold_integrals`, the integral state logged before its update, then
``control_step``; ``control_tick`` composes the two), **actuate + integrate** (``plant_advance``),
then :func:`fleet.sim.kernels.sensor_shift`. The pieces that dispatch over vehicle types and laws, and
the time loop ``simulate_ticks``, are in :mod:`fleet.sim.plant_template` (compiled as the module of
:func:`fleet.sim.dispatch.plant_kernels`); the time loop and :class:`fleet.bus.drivers.SimDriver`
compose the same functions, so they execute the same floating-point operations.

Measurement noise: vehicle i draws from its own stream ``numpy.random.default_rng([seed, i])``,
one row of ``n_i`` standard normals per tick (times the sigmas), in tick order. numpy's
``Generator`` fills arrays sequentially, so the stream does not depend on how many ticks are
drawn at once (:class:`NoiseStream`): the simulator's chunks, a rig's ticks and a batch all see
the same noise.

Reference counts: numba increments the count of every array of a Plant/Controller/Sensor namedtuple
that an inlined function receives (it copies its arguments) or that a view is taken of, and drops the
pair only when no opaque call lies between and no other decrement is left in the function; each pair
is an atomic add per call. The per-tick kernels therefore pass the namedtuples to non-inlined
functions (borrowed), copy by element loops instead of slices or broadcasts, and avoid guards such as
``array.any()`` whose leftover decrement blocked the pruning of all the others (``control_step`` had 42
pairs per call: 10 of its 14 ms per 20 000 ticks; the linear-model branch of the vehicle dispatch did
the same to ``plant_advance``: 42 of 54 ms). ``inspect_llvm()`` of a kernel compiled without the cache
(``NUMBA_CACHE_DIR`` empty) shows what is left (``NRT_incref``).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .kernels import Sensor, sensor_reset

#: ticks a :class:`NoiseStream` draws at once when read tick by tick (does not change the draws)
NOISE_BLOCK = 256


@dataclass(frozen=True)
class Sensing:
    """What the sensors of a fleet (or of one vehicle) do, flat over its states (SI units).

    ``qstep``: encoder step per state (rad; 0 = not quantised); ``sigma``: Gaussian noise sigma per
    state; ``rate_of``: -1 for a state measured as truth + noise, ``a`` for a rate measured as the
    backward difference of state ``a`` (``plant.rates: difference``); ``delay``: transport delay in
    control ticks.
    """

    qstep: np.ndarray
    sigma: np.ndarray
    rate_of: np.ndarray
    delay: int

    def sensor(self, S: np.ndarray, Ts: float) -> Sensor:
        """A fresh sensor for the plant state S (the ring filled with its noise-free measurement)."""
        n = self.qstep.shape[0]
        rates = np.flatnonzero(self.rate_of >= 0).astype(np.int64)
        sensor = Sensor(qstep=self.qstep, diff_rate=rates, diff_of=self.rate_of[rates].astype(np.int64), Ts=float(Ts),
                        ybuf=np.empty((self.delay + 1, n)), head=np.zeros(1, dtype=np.int64), last=np.empty(n))
        sensor_reset(sensor, S)
        return sensor


class NoiseStream:
    """Measurement noise of one vehicle: ``default_rng([seed, index])``, a row per tick, times ``sigma``.

    :meth:`take` (the next ``rows`` ticks) and :meth:`next_row` (the next tick) read the same stream in
    order and may be mixed; a stream with every sigma 0 draws nothing and gives zeros.
    """

    def __init__(self, seed: int, index: int, sigma: np.ndarray):
        self.sigma = np.asarray(sigma, dtype=float)
        self.n = self.sigma.shape[0]
        self.rng = np.random.default_rng([seed, index]) if self.sigma.any() else None
        self._block = np.zeros((0, self.n))
        self._pos = 0
        self._scratch = np.empty((0, self.n))

    def _draw(self, rows: int) -> np.ndarray:
        if self.rng is None:
            return np.zeros((rows, self.n))
        return self.rng.standard_normal((rows, self.n)) * self.sigma

    def take(self, rows: int) -> np.ndarray:
        """Noise of the next ``rows`` ticks, shape (rows, n)."""
        out = np.empty((rows, self.n))
        self.take_into(out)
        return out

    def take_into(self, out: np.ndarray, zeroed: bool = False) -> None:
        """Write the noise of the next ``out.shape[0]`` ticks into ``out`` (rows, n), which may be a strided
        view (a fleet's columns): the same numbers as :meth:`take`, drawn in place into a scratch block
        (``Generator.standard_normal(out=)``, the same stream) and scaled straight into ``out``.
        ``zeroed``: ``out`` holds zeros already, so a silent stream (every sigma 0) writes nothing."""
        rows = out.shape[0]
        kept = self._block[self._pos : self._pos + rows]
        self._pos += kept.shape[0]
        if self.rng is None:  # silent: its rows (kept ones too) are zeros
            if not zeroed:
                out.fill(0.0)
            return
        out[: kept.shape[0]] = kept
        rest = out[kept.shape[0] :]
        if not rest.shape[0]:
            return
        if self._scratch.shape[0] < rest.shape[0]:
            self._scratch = np.empty((rest.shape[0], self.n))
        scratch = self._scratch[: rest.shape[0]]
        self.rng.standard_normal(out=scratch)
        np.multiply(scratch, self.sigma, out=rest)

    def unread(self) -> None:
        """Give back the row the last :meth:`next_row` returned: the next read returns it again."""
        self._pos -= 1

    def next_row(self) -> np.ndarray:
        """Noise of the next tick, shape (n,) (drawn :data:`NOISE_BLOCK` ticks at a time)."""
        if self._pos == self._block.shape[0]:
            self._block, self._pos = self._draw(NOISE_BLOCK), 0
        self._pos += 1
        return self._block[self._pos - 1]


class FleetNoise:
    """The noise streams of a fleet's vehicles side by side: ``take(rows)`` is (rows, n_total)."""

    def __init__(self, seed: int, sigma: np.ndarray, xoff: np.ndarray):
        self.xoff = np.asarray(xoff)
        self.streams = [NoiseStream(seed, i, sigma[self.xoff[i] : self.xoff[i + 1]]) for i in range(len(xoff) - 1)]

    def take(self, rows: int) -> np.ndarray:
        out = np.empty((rows, int(self.xoff[-1])))
        self.take_into(out)
        return out

    def take_into(self, out: np.ndarray, zeroed: bool = False) -> None:
        """Write the next ``out.shape[0]`` ticks of every stream into its columns of ``out`` (rows, n_total);
        ``zeroed``: as :meth:`NoiseStream.take_into`."""
        for s, a, b in zip(self.streams, self.xoff[:-1], self.xoff[1:]):
            s.take_into(out[:, a:b], zeroed)
