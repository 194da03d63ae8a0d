"""moma-stack up: one sim process and one policy process per agent, logs forwarded with prefixes.

Shuts everything down on Ctrl-C or when any process dies; the exit code says which:
0 = the sim finished its episodes, 3 = the sim died, 10 + i = agent i died or failed its configure/activate,
128 + the signal = stopped by SIGINT (130), SIGTERM (143) or SIGHUP (129), after stopping every node.

The policy nodes are managed (lifecycle) nodes: the launcher configures every agent (load and verify its
bundle), then activates every agent (start answering), and on stop shuts them down (moma_bringup.lifecycle).

Across machines each host starts its share with `--only` (`sim`, `agents`, `agent:1,2`); parameters come
from flags and from a ROS 2 YAML file (`--params-file`, as `ros2 run ... --ros-args --params-file`): the
nodes' defaults, then the file, then the flags given (the later wins, as rcl applies them in order).
"""
from __future__ import annotations

import argparse
import os
import signal
import subprocess
import sys
import threading
import time

import moma_ac
from moma_ac.deploy import bundle as bundles
from moma_ac.deploy.omega import validate
from moma_ac.util import stop as stopping  # (stop() is this module's: stopping the nodes)
from moma_ac.util.child_process import dies_with_this_process
from moma_ac.util.cli_args import add_bundle, add_omega, bundle_of, task_help
from moma_ac.util.errors import MomaError
from moma_bringup import defaults
from moma_bringup.lifecycle import Driver
from moma_bringup.nodes import stack_nodes
from moma_common import graph


def ros_args(params: dict, node_name: str | None = None, namespace: str | None = None,
             params_file: str | None = None) -> list[str]:
    """The `--ros-args` of one node: its name and namespace as remaps (the ROS 2 convention), the params file,
    then -p params (after the file, so they override it)."""
    out = ["--ros-args"]
    if node_name:
        out += ["-r", f"__node:={node_name}"]
    if namespace:
        out += ["-r", f"__ns:={namespace}"]
    if params_file:
        out += ["--params-file", params_file]
    for k, v in params.items():
        if isinstance(v, bool):
            v = str(v).lower()
        elif v == "":
            v = "''"  # YAML's empty string (rcl refuses `name:=` with nothing after it)
        elif isinstance(v, (list, tuple)):
            v = "[" + ",".join(str(float(x)) for x in v) + "]"
        out += ["-p", f"{k}:={v}"]
    return out


SIM_FLAGS = ("seed", "mode", "action_timeout", "control_qos", "episodes", "realtime_factor", "max_episode_steps",
             "frame_prefix", "publish_clock")


def parse_only(spec: str | None, n_agents: int) -> tuple[bool, list[int]]:
    """--only: (start the sim?, the agents to start). None = everything."""
    if spec is None:
        return True, list(range(n_agents))
    sim, agents = False, []
    for part in spec.split(";"):
        part = part.strip()
        if part == "sim":
            sim = True
        elif part == "agents":
            agents += range(n_agents)
        elif part.startswith("agent:"):
            try:
                agents += [int(x) for x in part[len("agent:"):].split(",")]
            except ValueError:
                raise MomaError(f"--only {spec!r}: agent:I,J takes agent indices, e.g. agent:0,2") from None
        else:
            raise MomaError(f"--only {spec!r}: give sim, agents or agent:I,J (';' joins them: 'sim;agent:0')")
    bad = [i for i in agents if not 0 <= i < n_agents]
    if bad:
        raise MomaError(f"--only {spec!r}: the bundle has agents 0-{n_agents - 1}, not {bad}")
    return sim, sorted(set(agents))


def commands(args, n_agents: int, task: str) -> list[tuple[str, list[str]]]:
    """(label, command line) of each node this host starts: moma_bringup.nodes' list, as `python -m` processes."""
    start_sim, agents = parse_only(args.only, n_agents)
    pf = os.path.abspath(args.params_file) if args.params_file else None
    # only the flags given: the rest is the node's default or the params file's
    sim = {k: getattr(args, k) for k in SIM_FLAGS if getattr(args, k) is not None}
    if args.paused:
        sim["paused"] = True
    agent_params = {}
    # the sim's observation / action QoS where this launcher knows the sim's mode (a params file may set it:
    # then the agents' default, which matches a sim of either kind)
    mode = args.mode or (None if pf else defaults.SIM["mode"])
    if mode or args.control_qos:
        agent_params["control_qos"] = graph.control_reliability(mode, args.control_qos or "")
    specs = stack_nodes(args.bundle, task, args.namespace, sim=sim if start_sim else None, agents=agents,
                        agent_params=agent_params, preference=args.preference, managed=True)  # bring_up drives them
    return [(s.label, [sys.executable, "-m", s.module, *ros_args(s.parameters, s.name, s.namespace, pf)])
            for s in specs]


def check_params_file(path: str) -> None:
    """One clear line for a file rcl would reject with a parser trace: readable YAML, node names -> ros__parameters."""
    import yaml
    try:
        doc = yaml.safe_load(open(path))
    except (OSError, yaml.YAMLError) as e:
        raise MomaError(f"--params-file {path!r}: {' '.join(str(e).split())}") from None  # YAML's errors span lines
    if not isinstance(doc, dict) or not all(isinstance(v, dict) and "ros__parameters" in v for v in doc.values()):
        raise MomaError(f"--params-file {path!r}: expected node names (e.g. /moma/sim, /**) each with "
                        "ros__parameters, as `ros2 param dump` writes")


def forward(prefix: str, stream) -> None:
    for line in iter(stream.readline, ""):
        sys.stdout.write(f"[{prefix}] {line}")
        sys.stdout.flush()


def up(args) -> int:
    manifest = bundles.read_manifest(args.bundle)
    task = args.task or manifest["task_id"]  # the bundle knows its task
    if manifest["task_id"] != task:
        raise MomaError(f"bundle {args.bundle!r} was trained for {manifest['task_id']!r}, not {task!r}")
    if args.preference is not None:  # the sim's and every agent's rule (a point of the simplex), before anything starts
        try:
            validate(args.preference, int(manifest["omega_dim"]))
        except MomaError as e:
            raise MomaError(f"--omega: {e}; the bundle's objectives: {', '.join(manifest['objectives'])}") from None
    if args.params_file:
        check_params_file(args.params_file)
    cmds = commands(args, len(manifest["agents"]), task)
    if not cmds:
        raise MomaError(f"--only {args.only!r} starts nothing")
    env = {**os.environ, "PYTHONUNBUFFERED": "1"}  # the ROS environment as the user has it (defaults.py says why)
    print(f"[stack] {graph.ros_environment(env)} namespace={args.namespace}; any shell with the same environment "
          f"reaches it (moma-pref, moma-announce, ros2 topic pub)", flush=True)
    # SIGTERM (kill, systemd, a container stop) and SIGHUP stop the nodes like Ctrl-C: without this the
    # interpreter dies at once and the nodes, in their own sessions, keep running
    stopping.install(STOP_SIGNALS)  # each raises moma_ac.util.stop.Interrupted, naming itself
    procs, forwarders = [], []
    # SIGINT to each node if this launcher dies, however it dies (the nodes run in sessions of their own, so a
    # terminal's Ctrl-C reaches the launcher only; without it a launcher killed by SIGKILL would orphan them)
    preexec = dies_with_this_process(signal.SIGINT)
    driver = None
    try:  # a signal while they start stops those started so far, like one after
        for name, cmd in cmds:
            proc = subprocess.Popen(cmd, env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
                                    start_new_session=True, preexec_fn=preexec)
            forwarders.append(threading.Thread(target=forward, args=(name, proc.stdout), daemon=True))
            forwarders[-1].start()
            procs.append((name, proc))
            print(f"[stack] started {name} (pid {proc.pid})", flush=True)
        agents = [name for name, _ in procs if name.startswith("agent_")]
        if agents:
            driver = Driver([graph.policy_node_name(int(a.split("_")[1])) for a in agents], args.namespace)
            code = bring_up(driver, procs)
            if code:
                return code
        return wait_for_exit(procs)
    except KeyboardInterrupt as e:
        e = stopping.as_interrupted(e)
        print(f"[stack] interrupted by {stopping.signal_name(e.signum)}; stopping", flush=True)
        for sig in STOP_SIGNALS:  # a second signal must not cut the clean stop short
            signal.signal(sig, signal.SIG_IGN)
        return e.exit_code
    finally:
        # the sim first: nothing waits on it. Then the agents' shutdown transition: each finalizes and exits by
        # itself; an agent whose process is gone is not waited for (its answer can be lost as it exits)
        interrupted = interrupt([proc for name, proc in procs if not name.startswith("agent_")])
        if driver is not None:
            by_node = {graph.policy_node_name(int(name.split("_")[1])): proc for name, proc in procs
                       if name.startswith("agent_")}
            driver.transition(list(driver.clients), "shutdown", timeout=3.0,
                              exited=lambda node: by_node[node].poll() is not None)
            driver.close()
        stop(procs, interrupted=interrupted)
        for t in forwarders:  # the nodes' last lines (their shutdown) are printed before the launcher exits
            t.join(timeout=2.0)


def bring_up(driver: Driver, procs) -> int:
    """Configure every agent, then activate every agent; 0, or the exit code naming the first that failed
    (its own log line, forwarded above, says why)."""
    alive = lambda: all(p.poll() is None for _, p in procs)
    names = list(driver.clients)
    missing = driver.wait_for_services(LIFECYCLE_WAIT_S, alive)
    if not alive():
        return wait_for_exit(procs)
    if missing:
        print(f"[stack] no lifecycle services from {', '.join(missing)} after {LIFECYCLE_WAIT_S:.0f} s; stopping",
              flush=True)
        return agent_exit_code(missing[0])
    for label in ("configure", "activate"):
        failed = driver.transition(names, label, alive=alive)
        if not alive():
            return wait_for_exit(procs)
        if failed:
            print(f"[stack] {failed[0]}: {label} failed (its log says why); stopping the stack", flush=True)
            return agent_exit_code(failed[0])
    print(f"[stack] {', '.join(names)} configured and active", flush=True)
    return 0


LIFECYCLE_WAIT_S = 60.0  # an agent's start-up (imports, rclpy, discovery) takes seconds on a loaded machine


def agent_exit_code(node_name: str) -> int:
    return 10 + int(node_name.split("_")[1])


# SIGINT explicitly too: a stack started as a script's background job inherits SIGINT ignored
STOP_SIGNALS = (signal.SIGINT, signal.SIGTERM, signal.SIGHUP)


def wait_for_exit(procs) -> int:
    """Block until a process exits; the stack's exit code says which (see the module docstring)."""
    while True:
        for name, proc in procs:
            rc = proc.poll()
            if rc is None:
                continue
            if name == "sim" and rc == 0:
                print("[stack] sim finished its episodes; stopping", flush=True)
                return 0
            print(f"[stack] {name} (pid {proc.pid}) exited with code {rc}; stopping the stack", flush=True)
            return 3 if name == "sim" else agent_exit_code(name)
        time.sleep(0.1)


def interrupt(procs) -> set[int]:
    """SIGINT to each process still running; their pids."""
    sent = set()
    for proc in procs:
        if proc.poll() is None:
            proc.send_signal(signal.SIGINT)
            sent.add(proc.pid)
    return sent


def stop(procs, grace: float = 5.0, interrupted: set[int] = frozenset()) -> None:
    """SIGINT (once: a second one would cut a node's clean shutdown short), then SIGKILL after `grace` s."""
    interrupt([proc for _, proc in procs if proc.pid not in interrupted])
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
    dflt = lambda k: f"(default: the params file's, else {d[k]})"
    add_bundle(u, "the policy bundle every agent runs (moma-export --out); its manifest says how many agents")
    u.add_argument("--task", help=task_help(moma_ac.TASKS, external=False) + " (default: the bundle's task)")
    u.add_argument("--mode", choices=["lockstep", "realtime"], help="lockstep: the sim waits for every agent's "
                   "answer; realtime: it steps at the control rate with the answers there " + dflt("mode"))
    u.add_argument("--seed", type=int, help="episode k resets with seed + k " + dflt("seed"))
    u.add_argument("--episodes", type=int, help="0 = forever " + dflt("episodes"))
    u.add_argument("--action-timeout", type=float, help="seconds an agent's answer may take (docs/ros.md, "
                   "*Deadlines*) " + dflt("action_timeout"))
    u.add_argument("--control-qos", choices=graph.CONTROL_QOS, help="observations and actions: best_effort (depth 1) "
                   "or reliable (default: the mode's: reliable in lockstep, best_effort in realtime)")
    u.add_argument("--realtime-factor", type=float, help="realtime: the control rate x this " + dflt("realtime_factor"))
    u.add_argument("--max-episode-steps", type=int, help="episode length (truncation) " + dflt("max_episode_steps"))
    u.add_argument("--only", metavar="PART", help="start only this host's share: sim, agents, agent:I,J "
                   "(';' joins: 'sim;agent:0'); default: everything")
    u.add_argument("--params-file", metavar="YAML", help="ROS 2 parameters file for every node it starts "
                   "(`ros2 param dump` format); the flags given override it")
    u.add_argument("--namespace", default=defaults.NAMESPACE, help="ROS namespace of every node (two stacks on one "
                   "domain need two namespaces)")
    add_omega(u, "initial omega of the sim and every agent, checked against the bundle before anything starts",
              "--preference", dest="preference")
    u.add_argument("--frame-prefix", help="prefix of the sim's TF frames (default: the namespace and a slash, robot2/ "
                   "for /robot2; none in /moma)")
    u.add_argument("--publish-clock", dest="publish_clock", action="store_true", default=None,
                   help="the sim publishes /clock (the default)")
    u.add_argument("--no-clock", dest="publish_clock", action="store_false", help="the sim does not publish /clock: "
                   "for every stack but one on a domain (two sources make /clock jump backwards)")
    u.add_argument("--paused", action="store_true", help="start the sim paused (attach monitors, then "
                   "unpause: the /<ns>/sim/pause service or `ros2 param set /<ns>/sim paused false`)")
    e = sub.add_parser("estop", help="engage (or --release) the running sim's e-stop (its ~/estop service)")
    e.add_argument("--release", action="store_true", help="release the latched e-stop (the sim steps again once "
                   "every agent answered)")
    e.add_argument("--namespace", default=defaults.NAMESPACE, help="ROS namespace of the stack (moma-stack up "
                   "--namespace)")
    e.add_argument("--wait", type=float, default=5.0, help="seconds to wait for the sim's service, then its answer")
    args = p.parse_args(argv)
    if args.command == "estop":
        from moma_bringup.estop import call_estop
        return call_estop(not args.release, args.namespace, args.wait)
    bundle_of(u, args)
    try:
        return up(args)
    except MomaError as e:
        print(f"moma-stack: error: {e}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    raise SystemExit(main())
