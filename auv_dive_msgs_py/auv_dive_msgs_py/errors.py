"""Errors that the user's edge (CLI, node parameters) turns into exit code 2."""


class BadInput(ValueError):
    """Invalid user input. The message is one line naming the bad value."""
