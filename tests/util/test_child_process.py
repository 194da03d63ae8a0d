"""moma_ac.util.child_process: a child started with dies_with_this_process gets its signal when its parent dies,
however the parent dies (SIGKILL: no chance to clean up), and runs at the niceness asked."""
import os
import signal
import subprocess
import sys
import textwrap
import time

# The parent: starts the child with the preexec_fn, prints the child's pid, then waits to be killed.
PARENT = textwrap.dedent("""
    import signal, subprocess, sys, time
    from moma_ac.util.child_process import dies_with_this_process
    child = subprocess.Popen([sys.executable, "-c", sys.argv[1], sys.argv[2]],
                             preexec_fn=dies_with_this_process(int(sys.argv[3]), niceness=int(sys.argv[4])))
    print(child.pid, flush=True)
    time.sleep(600)
""")
# The child: says it is ready, and on SIGINT writes a marker (a clean stop), else sleeps until killed.
CHILD = textwrap.dedent("""
    import pathlib, signal, sys, time
    marker = pathlib.Path(sys.argv[1])
    signal.signal(signal.SIGINT, lambda *_: (marker.write_text("interrupted"), sys.exit(0)))
    marker.with_suffix(".ready").write_text("ready")
    time.sleep(600)
""")


def _alive(pid: int) -> bool:
    try:
        with open(f"/proc/{pid}/stat") as f:
            return f.read().split(") ")[1][0] != "Z"
    except FileNotFoundError:
        return False


def _start(tmp_path, sig: int, niceness: int):
    marker = tmp_path / "marker"
    parent = subprocess.Popen([sys.executable, "-c", PARENT, CHILD, str(marker), str(sig), str(niceness)],
                              stdout=subprocess.PIPE, text=True)
    child = int(parent.stdout.readline())
    deadline = time.monotonic() + 30
    while not marker.with_suffix(".ready").exists() and time.monotonic() < deadline:
        time.sleep(0.05)
    assert marker.with_suffix(".ready").exists(), "the child never started"
    return parent, child, marker


def _kill_parent_and_wait_for(child: int, parent: subprocess.Popen) -> bool:
    parent.kill()  # SIGKILL: the parent cannot stop its child itself
    parent.wait(timeout=10)
    deadline = time.monotonic() + 20
    while _alive(child) and time.monotonic() < deadline:
        time.sleep(0.05)
    return not _alive(child)


def _reap(parent: subprocess.Popen, child: int) -> None:
    for pid in (parent.pid, child):
        try:
            os.kill(pid, signal.SIGKILL)
        except ProcessLookupError:
            pass
    parent.wait(timeout=10)


def test_a_child_is_killed_when_its_parent_is_and_runs_at_the_niceness_asked(tmp_path):
    parent, child, marker = _start(tmp_path, signal.SIGKILL, 7)
    try:
        with open(f"/proc/{child}/stat") as f:
            nice = int(f.read().split(") ")[1].split()[16])
        assert nice == os.nice(0) + 7 or nice == 19
        assert _kill_parent_and_wait_for(child, parent)
        assert not marker.exists()  # SIGKILL: no handler ran
    finally:
        _reap(parent, child)


def test_a_child_asked_for_sigint_stops_cleanly_when_its_parent_is_killed(tmp_path):
    parent, child, marker = _start(tmp_path, signal.SIGINT, 0)
    try:
        assert _kill_parent_and_wait_for(child, parent)
        assert marker.read_text() == "interrupted"
    finally:
        _reap(parent, child)
