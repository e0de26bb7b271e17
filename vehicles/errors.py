"""The error every vehicle-model module raises for bad input (no dependencies, cheap to import)."""


class ModelError(ValueError):
    """Bad input to a vehicle model: names the offending item."""
