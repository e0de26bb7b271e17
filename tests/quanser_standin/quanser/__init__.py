"""A stand-in for Quanser's Python SDK (tests only): see :mod:`quanser.hardware`."""
