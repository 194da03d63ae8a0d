"""Per-host bring-up with moma-stack: `--only` starts one host's share of the graph (two launchers compose one
graph, as two machines would), `--params-file` sets node parameters the ROS 2 way with the flags given on top."""
import os
import signal
import subprocess
import time

from conftest import BIN
from ros_graph import fresh_domain_id


def launch(tmp_path, name, env, *args):
    log = open(tmp_path / f"{name}.log", "w")
    proc = subprocess.Popen([str(BIN / "moma-stack"), "up", *map(str, args)], env=env, stdout=log,
                            stderr=subprocess.STDOUT, start_new_session=True)
    return proc, tmp_path / f"{name}.log"


def reap(*procs):
    for p in procs:
        if p.poll() is None:
            os.killpg(p.pid, signal.SIGINT)
    for p in procs:
        try:
            p.wait(timeout=20)
        except subprocess.TimeoutExpired:
            os.killpg(p.pid, signal.SIGKILL)
            p.wait()


def wait_for_text(path, text: str, timeout: float) -> str:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if text in path.read_text():
            return path.read_text()
        time.sleep(0.1)
    raise AssertionError(f"timed out after {timeout}s waiting for {text!r} in {path.name}:\n{path.read_text()}")


def ros_env():
    return {**os.environ, "ROS_DOMAIN_ID": str(fresh_domain_id()), "ROS_AUTOMATIC_DISCOVERY_RANGE": "LOCALHOST",
            "PYTHONUNBUFFERED": "1"}


def test_two_launchers_each_start_their_share_of_one_graph(actor_and_bundle, tmp_path):
    _, path = actor_and_bundle
    env = ros_env()
    host_a, log_a = launch(tmp_path, "host_a", env, path, "--only", "sim", "--episodes", 1,
                           "--max-episode-steps", 30)
    host_b, log_b = launch(tmp_path, "host_b", env, path, "--only", "agents")
    try:
        # the sim steps only with both agents' answers: its episode ends only if host b's agents joined it
        assert host_a.wait(timeout=120) == 0, log_a.read_text()
        a = log_a.read_text()
        assert "[stack] started sim" in a and "started agent_" not in a and "in 30 steps" in a
        b = wait_for_text(log_b, "[stack] started agent_1", 10)
        assert "[stack] started agent_0" in b and "started sim" not in b and host_b.poll() is None
        os.killpg(host_b.pid, signal.SIGINT)
        assert host_b.wait(timeout=30) == 130
    finally:
        reap(host_a, host_b)


def test_params_file_sets_node_parameters_and_the_flags_given_override_it(actor_and_bundle, tmp_path):
    _, path = actor_and_bundle
    params = tmp_path / "params.yaml"
    params.write_text("/moma/sim:\n  ros__parameters:\n    seed: 7\n    max_episode_steps: 40\n    episodes: 2\n"
                      "/moma/agent_1_policy:\n  ros__parameters:\n    stale_periods: 80\n")
    env = ros_env()
    stack, log = launch(tmp_path, "stack", env, path, "--params-file", params, "--seed", 3)
    try:
        assert stack.wait(timeout=120) == 0, log.read_text()
        text = log.read_text()
        assert "seed 3" in text  # the flag over the file
        assert text.count("in 40 steps") == 2  # the file over the node's defaults (1000 steps, episodes forever)
    finally:
        reap(stack)


def test_only_and_params_file_refuse_bad_input_with_one_line(actor_and_bundle, tmp_path):
    _, path = actor_and_bundle
    (tmp_path / "list.yaml").write_text("- 1\n- 2\n")
    (tmp_path / "broken.yaml").write_text("/moma/sim: [\n")
    for args, needle in [(["--only", "agent:5"], "the bundle has agents 0-1, not [5]"),
                         (["--only", "robot"], "give sim, agents or agent:I,J"),
                         (["--only", "agent:x"], "agent:I,J takes agent indices"),
                         (["--params-file", tmp_path / "missing.yaml"], "No such file"),
                         (["--params-file", tmp_path / "list.yaml"], "expected node names"),
                         (["--params-file", tmp_path / "broken.yaml"], "--params-file"),
                         (["--task", "Hopper-3x1"], "was trained for 'HalfCheetah-2x3'")]:
        r = subprocess.run([str(BIN / "moma-stack"), "up", str(path), *map(str, args)], env=ros_env(),
                           capture_output=True, text=True, timeout=60)
        assert r.returncode == 2 and needle in r.stderr and len(r.stderr.strip().splitlines()) == 1, (args, r.stderr)
        assert "[stack] started" not in r.stdout
