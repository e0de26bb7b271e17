"""helilab plug-ins for helilab's own tests: a vehicle type, a control law and a backend, each found
through its entry point (pyproject.toml) with no edit of helilab."""
