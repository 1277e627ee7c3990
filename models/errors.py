"""The one exception type that reaches users as a single line."""


class IdseError(Exception):
    """A user-facing error: its message is one line that names the bad field or value."""
