"""Errors that mean the user's input is wrong (a config value, a file): reported in one line, no traceback."""


class UserInputError(ValueError):
    """A bad config value or input file; the message says which and why."""
