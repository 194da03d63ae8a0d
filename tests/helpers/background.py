"""The suite's long CPU-bound jobs (the short learning run, the shipped bundles' evaluations), started as soon as
collection ends, at nice 19, so that they run on the CPU the rest of the suite leaves idle (ROS tests mostly wait
on their processes) instead of after it, two at a time, in the order of the tests that check them. Such a test is
marked `@pytest.mark.background(name)` and waits with `finished(name)`; its figures are those of a foreground
run: each job is bit-stable per thread count, whatever runs beside it."""
from __future__ import annotations

import json
import os
import queue
import shutil
import signal
import subprocess
import tempfile
import threading
from collections.abc import Callable
from pathlib import Path

from moma_ac.util.child_process import dies_with_this_process

REPO = Path(__file__).resolve().parents[2]
SHIPPED = sorted(p for p in (REPO / "bundles").glob("*") if (p / "manifest.json").is_file())


def _learning(out: Path, python: Path) -> list[str]:
    return [str(python), str(REPO / "tests" / "helpers" / "learning_job.py"), str(out / "result.json")]


def recorded_figures(bundle: Path) -> tuple[str, dict, dict | None]:
    """(this CPU's kind, the bundle's metrics.json, its figures for this kind of CPU or None)."""
    from moma_ac.core.device import cpu_capability
    cpu, recorded = cpu_capability(), json.loads((bundle / "metrics.json").read_text())
    return cpu, recorded, recorded if recorded.get("eval_cpu") == cpu else recorded.get("reproductions", {}).get(cpu)


def _shipped_eval(bundle: Path):
    def cmd(out: Path, python: Path) -> list[str]:
        _, recorded, expected = recorded_figures(bundle)
        threads = str((expected or recorded).get("eval_threads") or 1)  # the thread count it was measured at
        return [str(python.parent / "moma-eval"), str(bundle), "--threads", threads, "--json", str(out / "result.json"),
                "--png", str(out / "front.png")]
    return cmd


JOBS = {"learning": _learning, **{f"eval:{b.name}": _shipped_eval(b) for b in SHIPPED}}


class Job:
    def __init__(self, name: str, jobs: "Jobs"):
        self.name, self.jobs, self.out = name, jobs, jobs.root / name.replace(":", "_")
        self.out.mkdir(parents=True)
        self.log = self.out / "log.txt"  # a file, not a pipe: nobody reads a pipe while the job runs
        self.proc: subprocess.Popen | None = None
        self.error: str | None = None
        self.done = threading.Event()

    def run(self) -> None:
        """In a worker thread: start the job (unless the session is stopping), wait for it to exit."""
        try:
            with self.jobs.lock:
                if self.jobs.stopping.is_set():
                    return
                with open(self.log, "w") as log:
                    self.proc = subprocess.Popen(self.jobs.commands[self.name](self.out, self.jobs.python),
                                                 stdout=log, stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL,
                                                 preexec_fn=dies_with_this_process(signal.SIGKILL, niceness=19))
            self.proc.wait()
        except Exception as e:  # a command that cannot be built or started fails its test, not the thread
            self.error = f"{type(e).__name__}: {e}"
        finally:
            self.done.set()

    def wait(self, timeout: float) -> Path:
        """The job's output folder once it exited 0; AssertionError with why (its log's tail) otherwise."""
        if not self.done.wait(timeout):
            raise AssertionError(f"background job {self.name} not finished after {timeout:.0f} s")
        assert self.error is None, f"background job {self.name} could not start: {self.error}"
        assert self.proc is not None, f"background job {self.name} was stopped before it started"
        code = self.proc.returncode
        assert code == 0, f"background job {self.name} exited {code}:\n{self.log.read_text()[-3000:]}"
        return self.out


class Jobs:
    """A set of background jobs run in a given order, at most `slots` at a time (one per core: more would only
    share them), each reaped by pid."""

    def __init__(self, commands: dict[str, Callable[[Path, Path], list[str]]], python: Path, slots: int = 2):
        self.commands, self.python, self.slots = commands, python, slots
        self.jobs: dict[str, Job] = {}
        self.root = Path(tempfile.mkdtemp(prefix="moma-background-"))
        self.lock, self.stopping, self.workers = threading.Lock(), threading.Event(), []

    def start(self, names: list[str]) -> None:
        todo: queue.Queue[Job] = queue.Queue()
        for name in names:
            self.jobs[name] = Job(name, self)
            todo.put(self.jobs[name])

        def worker() -> None:
            while True:
                try:
                    todo.get_nowait().run()
                except queue.Empty:
                    return
        self.workers = [threading.Thread(target=worker, daemon=True) for _ in range(self.slots)]
        for w in self.workers:
            w.start()

    def finished(self, name: str, timeout: float = 850) -> Path:
        """Wait for a job (the calling test must be marked background(name))."""
        assert name in self.jobs, f"background job {name} was not started: mark the test background({name!r})"
        return self.jobs[name].wait(timeout)

    def stop(self) -> None:
        """Start nothing more, kill what still runs (a selection that ended early), reap each, remove the outputs."""
        with self.lock:
            self.stopping.set()
            for job in self.jobs.values():
                if job.proc is not None and job.proc.poll() is None:
                    job.proc.kill()
        for w in self.workers:
            w.join()
        shutil.rmtree(self.root, ignore_errors=True)


SUITE: Jobs | None = None  # the session's, started by conftest.pytest_collection_finish


def finished(name: str, timeout: float = 850) -> Path:
    assert SUITE is not None, "no background jobs in this session"
    return SUITE.finished(name, timeout)
