"""The errors a user can fix, and the one every vehicle-model module raises (no dependencies, cheap to import)."""


class UserError(Exception):
    """A mistake the user can fix: a file, an option, a name. The message says what and where, in one line;
    ``fleet`` prints it without a traceback and exits with code 2. Every other exception is a bug."""


class ModelError(UserError, ValueError):
    """Bad input to a vehicle model: names the offending item."""
