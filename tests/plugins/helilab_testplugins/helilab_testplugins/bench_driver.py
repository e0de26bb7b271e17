"""A rig driver from outside helilab: the simulator's truth plant under another name, found by the
entry point ``bench`` of the group ``helilab.drivers`` (``module:Class``: the module registers nothing
itself). A rig flying it says ``driver bench``; its run equals the simulation, as the ``sim`` driver's does."""

from fleet.bus.drivers.sim import SimDriver


class BenchDriver(SimDriver):
    """The experiment's truth plant on a lab's bench: the capabilities, the plant and the sensing of
    :class:`fleet.bus.drivers.sim.SimDriver`."""
