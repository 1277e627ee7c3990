"""The one exception type that reaches users as a single line."""


class IdseError(Exception):
    """A user-facing error: its message is one line that names the bad field or value; ``idse`` exits 2."""

    exit_status = 2


class RunDiverged(IdseError):
    """Valid input whose physics diverged (Drake failed, or the state became non-finite): one line saying what
    diverged and which fields most likely caused it; ``idse`` exits 1 (the input passed every check)."""

    exit_status = 1
