"""One exception type for every user-facing failure, so CLIs can print one line and exit non-zero; one warning
type for what a user should know but need not act on, printed by the CLIs as one line."""
import sys
import warnings


class MomaError(Exception):
    """A problem the user can act on (bad task id, corrupt bundle, unwritable directory...)."""


class MomaWarning(UserWarning):
    """Something a user should know (a run resumed from its previous checkpoint, a checkpoint without checksums)."""


def one_line_warnings(prog: str) -> None:
    """MomaWarnings as one line on stderr, `PROG: warning: MESSAGE` (Python's default adds the source line);
    every other warning as before."""
    default = warnings.showwarning

    def show(message, category, filename, lineno, file=None, line=None):
        if issubclass(category, MomaWarning):
            print(f"{prog}: warning: {message}", file=file or sys.stderr, flush=True)
        else:
            default(message, category, filename, lineno, file, line)
    warnings.showwarning = show
