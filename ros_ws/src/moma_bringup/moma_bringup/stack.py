"""moma-stack up: one sim process and one policy process per agent, logs forwarded with prefixes.

Shuts everything down on Ctrl-C or when any process dies; the exit code says which:
0 = the sim finished its episodes, 3 = the sim died, 10 + i = agent i died, 130 = interrupted.
"""
from __future__ import annotations

import argparse
import os
import signal
import subprocess
import sys
import threading
import time

from moma_ac import bundle as bundles
from moma_ac.errors import MomaError
from moma_bringup import defaults
from moma_common import graph


def ros_args(params: dict, node_name: str | None = None, namespace: str | None = None) -> list[str]:
    """The `--ros-args` of one node: its name and namespace as remaps (the ROS 2 convention), then -p params."""
    out = ["--ros-args"]
    if node_name:
        out += ["-r", f"__node:={node_name}"]
    if namespace:
        out += ["-r", f"__ns:={namespace}"]
    for k, v in params.items():
        if isinstance(v, bool):
            v = str(v).lower()
        elif isinstance(v, (list, tuple)):
            v = "[" + ",".join(str(float(x)) for x in v) + "]"
        out += ["-p", f"{k}:={v}"]
    return out


def commands(args, n_agents: int) -> list[tuple[str, list[str]]]:
    py = sys.executable
    sim = {"task": args.task, "seed": args.seed, "mode": args.mode, "action_timeout": args.action_timeout,
           "episodes": args.episodes, "realtime_factor": args.realtime_factor,
           "max_episode_steps": args.max_episode_steps}
    if args.paused:
        sim["paused"] = True
    if args.preference:  # the sim owns omega; the agents start with it too, so their first answers carry it
        sim["preference"] = args.preference
    cmds = [("sim", [py, "-m", "moma_sim.sim_node", *ros_args(sim, graph.SIM_NODE, args.namespace)])]
    for i in range(n_agents):
        params = {"bundle": os.path.abspath(args.bundle), "agent": i, "task": args.task}
        if args.preference:
            params["initial_preference"] = args.preference
        cmds.append((f"agent_{i}", [py, "-m", "moma_agents.policy_node",
                                    *ros_args(params, graph.policy_node_name(i), args.namespace)]))
    return cmds


def forward(prefix: str, stream) -> None:
    for line in iter(stream.readline, ""):
        sys.stdout.write(f"[{prefix}] {line}")
        sys.stdout.flush()


def up(args) -> int:
    manifest = bundles.read_manifest(args.bundle)
    if manifest["task_id"] != args.task:
        raise MomaError(f"bundle {args.bundle!r} was trained for {manifest['task_id']!r}, not {args.task!r}")
    env = {**os.environ, "PYTHONUNBUFFERED": "1"}  # the ROS environment as the user has it (defaults.py says why)
    print(f"[stack] {graph.ros_environment(env)} namespace={args.namespace}; any shell with the same environment "
          f"reaches it (moma-pref, moma-announce, ros2 topic pub)", flush=True)
    # SIGTERM (kill, systemd, a container stop) and SIGHUP stop the nodes like Ctrl-C: without this the
    # interpreter dies at once and the nodes, in their own sessions, keep running
    for sig in STOP_SIGNALS:
        signal.signal(sig, _interrupt)
    procs = []
    for name, cmd in commands(args, len(manifest["agents"])):
        proc = subprocess.Popen(cmd, env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
                                start_new_session=True)
        threading.Thread(target=forward, args=(name, proc.stdout), daemon=True).start()
        procs.append((name, proc))
        print(f"[stack] started {name} (pid {proc.pid})", flush=True)
    try:
        return wait_for_exit(procs)
    except KeyboardInterrupt:
        print("[stack] interrupted; stopping", flush=True)
        for sig in STOP_SIGNALS:  # a second signal must not cut the clean stop short
            signal.signal(sig, signal.SIG_IGN)
        return 130
    finally:
        stop(procs)


# SIGINT explicitly too: a stack started as a script's background job inherits SIGINT ignored
STOP_SIGNALS = (signal.SIGINT, signal.SIGTERM, signal.SIGHUP)


def _interrupt(signum, frame):
    raise KeyboardInterrupt


def wait_for_exit(procs) -> int:
    """Block until a process exits; the stack's exit code says which (see the module docstring)."""
    while True:
        for k, (name, proc) in enumerate(procs):
            rc = proc.poll()
            if rc is None:
                continue
            if name == "sim" and rc == 0:
                print("[stack] sim finished its episodes; stopping", flush=True)
                return 0
            print(f"[stack] {name} (pid {proc.pid}) exited with code {rc}; stopping the stack", flush=True)
            return 3 if name == "sim" else 10 + (k - 1)
        time.sleep(0.1)


def stop(procs, grace: float = 5.0) -> None:
    for _, proc in procs:
        if proc.poll() is None:
            proc.send_signal(signal.SIGINT)
    deadline = time.monotonic() + grace
    for _, proc in procs:
        try:
            proc.wait(timeout=max(0.1, deadline - time.monotonic()))
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()


def main(argv=None) -> int:
    p = argparse.ArgumentParser(prog="moma-stack", description=__doc__)
    sub = p.add_subparsers(dest="command", required=True)
    u = sub.add_parser("up", help="start sim + one policy process per agent")
    d = defaults.SIM
    u.add_argument("--task", default=d["task"])
    u.add_argument("--bundle", required=True)
    u.add_argument("--mode", default=d["mode"], choices=["lockstep", "realtime"])
    u.add_argument("--seed", type=int, default=d["seed"])
    u.add_argument("--episodes", type=int, default=d["episodes"], help="0 = forever")
    u.add_argument("--action-timeout", type=float, default=d["action_timeout"])
    u.add_argument("--realtime-factor", type=float, default=d["realtime_factor"])
    u.add_argument("--max-episode-steps", type=int, default=d["max_episode_steps"])
    u.add_argument("--namespace", default=defaults.NAMESPACE)
    u.add_argument("--preference", type=float, nargs="+", help="initial omega of every agent")
    u.add_argument("--paused", action="store_true", help="start the sim paused (attach monitors, then "
                   "unpause: the /<ns>/sim/pause service or `ros2 param set /<ns>/sim paused false`)")
    args = p.parse_args(argv)
    try:
        return up(args)
    except MomaError as e:
        print(f"moma-stack: error: {e}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    raise SystemExit(main())
