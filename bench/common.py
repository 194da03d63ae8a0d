"""Shared bench plumbing: locating the reference scripts and running them side by side."""
from __future__ import annotations

import os
import re
import subprocess
import sys
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
SHARED_BENCH = Path(os.environ.get("MOMA_SHARED_BENCH", REPO.parent / "shared" / "bench"))

SHAPES = {  # task -> (agents, padded obs, act per agent, objectives)
    "HalfCheetah-2x3": (2, 12, 3, 2),
    "HalfCheetah-6x1": (6, 9, 1, 2),
}


def reference(script: str, *args) -> dict[str, float]:
    path = SHARED_BENCH / script
    if not path.is_file():
        sys.exit(f"reference script {path} not found (set MOMA_SHARED_BENCH)")
    out = subprocess.run([sys.executable, str(path), *map(str, args)], capture_output=True, text=True, check=True).stdout
    return {k: float(v) for k, v in re.findall(r"(\w+)=([0-9.eE+-]+)", out)}


def proc_stat(pid: int | str) -> list[str]:
    """Fields of /proc/<pid>/stat after the command name (index 1 = parent pid, 11/12 = utime/stime ticks)."""
    text = open(f"/proc/{pid}/stat").read()
    return text[text.rindex(")") + 2:].split()


def cpu_seconds(stat: list[str]) -> float:
    """User + system CPU seconds of a process from its proc_stat fields."""
    return (int(stat[11]) + int(stat[12])) / os.sysconf("SC_CLK_TCK")


class Stack:
    """`moma-stack up ARGS` on a private ROS_DOMAIN_ID, and a monitor node that keeps the latest /diagnostics
    status of each node (keyed by the name inside /moma: "sim", "sim/agent_0", "agent_0_policy")."""

    def __init__(self, args: list[str], name: str, log=subprocess.DEVNULL):
        import random

        import rclpy
        from diagnostic_msgs.msg import DiagnosticArray
        from rclpy.executors import SingleThreadedExecutor
        self.domain = random.randint(101, 200)  # the tests draw 1-100
        self.env = {**os.environ, "ROS_DOMAIN_ID": str(self.domain), "ROS_AUTOMATIC_DISCOVERY_RANGE": "LOCALHOST"}
        self.proc = subprocess.Popen([sys.executable, "-m", "moma_bringup.stack", "up", *args], env=self.env,
                                     stdout=log, stderr=subprocess.STDOUT, start_new_session=True)
        self.ctx = rclpy.Context()
        rclpy.init(context=self.ctx, domain_id=self.domain)
        self.node = rclpy.create_node(name, context=self.ctx)
        self.executor = SingleThreadedExecutor(context=self.ctx)
        self.executor.add_node(self.node)
        self.diag: dict[str, dict[str, str]] = {}
        self.node.create_subscription(DiagnosticArray, "/diagnostics", self._on_diag, 10)

    def _on_diag(self, m) -> None:
        for s in m.status:
            self.diag[s.name.removeprefix("/moma/")] = {k.key: k.value for k in s.values}

    def spin(self, seconds: float) -> None:
        self.executor.spin_once(timeout_sec=seconds)

    def close(self) -> None:
        """SIGINT (the launcher stops its nodes), SIGKILL after 20 s; then the monitor."""
        import signal
        os.killpg(self.proc.pid, signal.SIGINT)
        try:
            self.proc.wait(timeout=20)
        except subprocess.TimeoutExpired:
            os.killpg(self.proc.pid, signal.SIGKILL)
            self.proc.wait()
        self.node.destroy_node()
        self.ctx.try_shutdown()
