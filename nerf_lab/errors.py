"""Errors reported in one line, no traceback: the user's input is wrong (a config value, a file), or a run
stopped itself and says why."""


class UserInputError(ValueError):
    """A bad config value or input file; the message says which and why."""


class RunStopped(RuntimeError):
    """A run that stopped itself before its end (e.g. non-finite steps in a row); metrics.json says why."""
