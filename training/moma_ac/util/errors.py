"""One exception type for every user-facing failure, so CLIs can print one line and exit non-zero."""


class MomaError(Exception):
    """A problem the user can act on (bad task id, corrupt bundle, unwritable directory...)."""
