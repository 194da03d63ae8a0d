import os
import subprocess
import sys
from pathlib import Path

import pytest
import torch

REPO = Path(__file__).resolve().parents[1]
# the suite's helpers (tests/helpers: the ROS graph builder, background jobs, ...) import by their module names
sys.path.insert(0, str(Path(__file__).resolve().parent / "helpers"))
BIN = Path(sys.executable).parent
# every ROS test discovers on this host only (its processes and in-process nodes inherit it): with ROS_DOMAIN_ID
# from ros_graph.fresh_domain_id, a domain checked free, no test meets a graph it did not start
os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
# The in-process tests use small networks, which a second thread does not speed up; and OpenMP's
# spinning threads make a 2-thread update ~100x slower when the other core is busy (measured).
torch.set_num_threads(1)


def pytest_configure(config):
    config.addinivalue_line("markers", "background(*names): the test checks these jobs of tests/helpers/background.py")


def pytest_collection_modifyitems(items):
    """The tests that check background jobs go last (stable order otherwise): their jobs then have the whole
    suite's idle CPU to finish in before anyone waits for them."""
    items.sort(key=lambda item: item.get_closest_marker("background") is not None)


def pytest_collection_finish(session):
    """Start the long jobs that the selected tests check, in the background (tests/helpers/background.py)."""
    import background
    if session.config.option.collectonly:
        return
    names = list(dict.fromkeys(n for item in session.items for m in item.iter_markers("background") for n in m.args))
    unknown = set(names) - set(background.JOBS)
    if unknown:
        raise pytest.UsageError(f"unknown background jobs: {sorted(unknown)}")
    background.SUITE = background.Jobs(background.JOBS, Path(sys.executable))
    background.SUITE.start(names)  # in the order of the tests that check them


def pytest_sessionfinish(session):
    import background
    if background.SUITE is not None:
        background.SUITE.stop()


def run_cli(*args, timeout=300, **kw):
    """Run a console script of the project's venv; returns CompletedProcess with text output."""
    return subprocess.run([str(BIN / args[0]), *map(str, args[1:])], capture_output=True, text=True,
                          timeout=timeout, **kw)


@pytest.fixture(scope="session")
def cheetah_spec():
    from moma_ac.core import testbed
    return testbed.task_spec("HalfCheetah-2x3")


@pytest.fixture
def actor_and_bundle(tmp_path, cheetah_spec):
    """A randomly initialised actor for HalfCheetah-2x3 and its exported bundle."""
    from moma_ac.deploy import bundle
    from moma_ac.core.networks import MultiHeadActor
    torch.manual_seed(3)
    s = cheetah_spec
    actor = MultiHeadActor(s.obs_dim, s.act_dims, s.n_objectives, (64, 64))
    path = bundle.export(actor, s, tmp_path / "bundle", algorithm="moma-td3", steps=0, seed=3)
    return actor, path


@pytest.fixture
def second_bundle(tmp_path, cheetah_spec):
    """Another HalfCheetah-2x3 bundle (other weights, same spec): what a hot swap switches to."""
    from moma_ac.deploy import bundle
    from moma_ac.core.networks import MultiHeadActor
    torch.manual_seed(11)
    s = cheetah_spec
    return bundle.export(MultiHeadActor(s.obs_dim, s.act_dims, s.n_objectives, (64, 64)), s,
                         tmp_path / "bundle_b", algorithm="moma-td3", steps=1, seed=11)


def offline_returns(bundle_path, omega, seeds, steps, task="HalfCheetah-2x3"):
    """moma_ac evaluation of a bundle, one episode at a time, each action by the nodes' own step."""
    import numpy as np

    from moma_ac.deploy import bundle
    from moma_ac.core import testbed
    from moma_ac.core.evaluation import run_episodes
    torch.set_num_threads(1)
    policy = bundle.team_policy(bundle.load_team(bundle_path), per_message=True)
    out = []
    for s in seeds:
        env = testbed.make(task, max_episode_steps=steps)
        out.append(run_episodes(policy, [env], np.array([omega]), [s])[0])
    return np.array(out)


def random_batch(n, o, a, d, B=32, seed=0):
    g = torch.Generator().manual_seed(seed)
    w = torch.distributions.Dirichlet(torch.ones(d)).sample((B,))
    return {"obs": torch.randn(B, n, o, generator=g), "next_obs": torch.randn(B, n, o, generator=g),
            "actions": torch.rand(B, n, a, generator=g) * 2 - 1, "reward": torch.randn(B, d, generator=g),
            "terminated": (torch.rand(B, generator=g) < 0.2).float(), "w": w}


def _ros_graph(tmp_path, n_agents):
    from ros_graph import Listener, Processes, fresh_domain_id
    dom = fresh_domain_id()
    procs = Processes(dom, tmp_path)
    listener = Listener(dom, n_agents=n_agents)
    return procs, listener


def _close_ros_graph(procs, listener):
    listener.close()
    procs.close()
    # pytest shows a teardown's output only when the test failed: the nodes' last lines, for a flaky timeout
    for name in procs.procs:
        print(f"--- {name} (last 20 lines) ---", *procs.log(name).splitlines()[-20:], sep="\n")


@pytest.fixture
def ros(tmp_path):
    """(processes, listener) on a fresh ROS_DOMAIN_ID for a 2-agent task; every process reaped after."""
    procs, listener = _ros_graph(tmp_path, 2)
    yield procs, listener
    _close_ros_graph(procs, listener)


@pytest.fixture
def ros3(tmp_path):
    procs, listener = _ros_graph(tmp_path, 3)
    yield procs, listener
    _close_ros_graph(procs, listener)
