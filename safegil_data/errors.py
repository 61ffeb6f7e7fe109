"""The one exception type the CLI turns into a one-line message."""


class SafegilError(ValueError):
    """Bad input from a user: the message names the bad value and what is allowed."""
