"""Stopping on SIGINT and SIGTERM alike, as service managers expect (systemd, Docker, Kubernetes and `kill` send
SIGTERM; a terminal sends SIGINT).

`install()`: either signal raises `Interrupted` wherever the process is (a CLI's default). `GracefulStop`: within
it the first signal is only recorded, so a long job stops at its next safe point (a trainer: the end of the
episode, after writing its checkpoint); a second signal raises `Interrupted` at once. A process interrupted before
its job is done exits 128 + the signal's number (130 for SIGINT, 143 for SIGTERM: `Interrupted.exit_code`).
"""
from __future__ import annotations

import signal
import sys
import threading

STOP_SIGNALS = (signal.SIGINT, signal.SIGTERM)


class Interrupted(KeyboardInterrupt):
    """A stop signal ended the job; `signum` says which (a KeyboardInterrupt: every `finally` and every handler of
    Ctrl-C applies)."""

    def __init__(self, signum: int = signal.SIGINT, message: str = ""):
        super().__init__(message)
        self.signum = int(signum)

    @property
    def exit_code(self) -> int:
        return 128 + self.signum


def signal_name(signum: int) -> str:
    try:
        return signal.Signals(signum).name
    except ValueError:
        return f"signal {signum}"


_received: list[int] = []  # the stop signals this process's handlers got, in order


def as_interrupted(e: KeyboardInterrupt) -> Interrupted:
    """`e` as an Interrupted naming its signal. Some code catches the Interrupted a handler raised and raises a
    plain KeyboardInterrupt instead (Ray's ray.wait / ray.get); the signal is then the last one received."""
    if isinstance(e, Interrupted):
        return e
    return Interrupted(_received[-1] if _received else signal.SIGINT, str(e))


def exit_code(e: BaseException) -> int:
    """128 + the signal of an Interrupted (or of the last stop signal received); 130 (SIGINT's) otherwise."""
    return as_interrupted(e).exit_code if isinstance(e, KeyboardInterrupt) else 128 + signal.SIGINT


def _raise(signum, frame):
    _received.append(signum)
    raise Interrupted(signum)


def install(signals=STOP_SIGNALS) -> None:
    """Every stop signal raises Interrupted (SIGINT too where it was ignored: a script's background job). Main
    thread only (Python delivers signals there); elsewhere nothing is changed."""
    if threading.current_thread() is threading.main_thread():
        for sig in signals:
            signal.signal(sig, _raise)


class GracefulStop:
    """`with GracefulStop(notice) as stop:` ... `if stop.requested: <write what must survive>; raise stop.interrupted()`.

    The first SIGINT/SIGTERM sets `signum` (and prints `notice`, one line on stderr); a second raises Interrupted
    at once. The previous handlers come back on exit. Outside the main thread it installs nothing (and `requested`
    stays False): the process's own handling applies."""

    def __init__(self, notice: str = ""):
        self.notice, self.signum, self._previous = notice, None, {}

    @property
    def requested(self) -> bool:
        return self.signum is not None

    def interrupted(self, message: str = "") -> Interrupted:
        return Interrupted(self.signum if self.signum is not None else signal.SIGINT, message)

    def _handle(self, signum, frame):
        _received.append(signum)
        if self.signum is not None:
            raise Interrupted(signum, f"{signal_name(signum)} again: stopped at once")
        self.signum = signum
        if self.notice:
            print(f"{signal_name(signum)}: {self.notice}", file=sys.stderr, flush=True)

    def __enter__(self) -> "GracefulStop":
        if threading.current_thread() is threading.main_thread():
            for sig in STOP_SIGNALS:
                self._previous[sig] = signal.signal(sig, self._handle)
        return self

    def __exit__(self, *exc) -> None:
        for sig, handler in self._previous.items():
            signal.signal(sig, handler if handler is not None else signal.SIG_DFL)
        self._previous = {}
