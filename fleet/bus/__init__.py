"""The helilab Zenoh bus: connects per-vehicle agents (controllers) to rigs (plants).

Modules, each with one job:

* :mod:`fleet.wire` (in the core: the recorder's ``truth.chunks`` hold its messages) -- binary message
  format (header + float64 payload), :class:`~fleet.wire.DropCounter`
* :mod:`fleet.bus.keys` -- key-expression scheme ``helilab/<fleet>/...`` and name validation
* :mod:`fleet.bus.session` -- explicit zenoh configuration, sessions, the router
* :mod:`fleet.bus.presence` -- rigs announcing themselves, discovery and waiting for rigs
* :mod:`fleet.bus.recorder` -- the run's recorder (``truth`` and typed events into ``truth.chunks``)
* :mod:`fleet.bus.replay` -- ``fleet replay DIR``: a recorded run republished in the replay key space
"""
