"""ONNX export (issue 18 section 1): every agent_<i>.onnx of the shipped bundles, run in onnxruntime, gives the
policy node's numpy step to 1e-5 on recorded observations, and is within float32 round-off (against a float64
forward pass, as numpy's step and torch's module are) on random and out-of-clip ones; the manifest lists
each file with its sha256 and input/output names; `moma-export --onnx` writes them."""
import copy
import shutil

import numpy as np
import onnx
import pytest
import torch

from conftest import REPO, run_cli
from moma_ac.deploy import bundle, onnx_agent
from moma_ac.core import onnx_export, testbed
from moma_ac.core.networks import agent_action, agent_modules

TASKS = ["HalfCheetah-2x3", "Hopper-3x1", "Walker2d-2x3"]


def recorded_observations(path, task, steps=200):
    """Each agent's raw local observations along an episode of the bundle's own team policy."""
    torch.set_num_threads(1)
    team = bundle.load_team(path)
    policy = bundle.team_policy(team)
    env = testbed.make(task, max_episode_steps=steps)
    obs, out = env.reset_arrays(seed=3).astype(np.float32), []
    w = np.array([[0.3, 0.7]], dtype=np.float32)
    for _ in range(steps):
        out.append(obs.copy())
        obs, _, term, trunc = env.step_arrays(policy(obs[None], w)[0])
        obs = obs.astype(np.float32)
        if term or trunc:
            break
    return np.array(out)  # [T, n_agents, padded obs_dim]


@pytest.mark.parametrize("task", TASKS)
def test_onnx_matches_the_numpy_step(task, tmp_path):
    path = shutil.copytree(REPO / "bundles" / task, tmp_path / task)
    entries = onnx_export.export_bundle(path)
    manifest = bundle.read_manifest(path)
    recorded = recorded_observations(path, task)
    rng = np.random.default_rng(0)
    for i, entry in enumerate(entries):
        agent = bundle.load_agent(path, i)
        assert manifest["agents"][i]["onnx"] == entry and entry["file"] == f"agent_{i}.onnx"
        assert bundle.sha256((path / entry["file"]).read_bytes()) == entry["sha256"]
        model = onnx.load(str(path / entry["file"]))
        onnx.checker.check_model(model)
        assert [x.name for x in model.graph.input] == ["obs", "omega"] and [y.name for y in model.graph.output] == ["action"]
        assert all(x.type.tensor_type.shape.dim[0].dim_param == "batch" for x in model.graph.input)
        session = onnx_agent.OnnxAgent(path / entry["file"], entry["sha256"])
        n, d = agent.spec.obs_dim, agent.omega_dim
        low = np.array([-np.inf if lo is None else lo for lo, _ in agent.spec.clip], dtype=np.float32)
        high = np.array([np.inf if hi is None else hi for _, hi in agent.spec.clip], dtype=np.float32)
        random_obs = rng.normal(size=(256, n)).astype(np.float32)
        # MaMuJoCo's clipped fields (Hopper's and Walker's velocities) far outside their clip: the graph clips
        beyond = random_obs.copy()
        clipped = np.isfinite(high)
        beyond[:, clipped] = 100.0 * np.sign(beyond[:, clipped])
        # Recorded observations: the ONNX file gives the node's numpy step to 1e-5 (measured <= 7e-6). Random ones
        # (off the training distribution) and ones beyond the clip make larger pre-activations on the trained
        # 256x256 nets, where float32 round-off between any two GEMMs reaches ~2e-5 (numpy's step and torch's own
        # module differ that much): there the file's error against a float64 pass must stay within 10x the worse of
        # two float32 evaluations' (numpy's step, torch's module), as a batch's max varies with GEMM order (Hopper's
        # agent 2 beyond the clip: numpy 1.2e-5, torch 1.9e-5, onnxruntime 5.3e-5, its Tanh alone exact to 2e-7);
        # a broken graph is off by ~0.1.
        trunk, head = agent_modules(agent)
        trunk64, head64 = copy.deepcopy(trunk).double(), copy.deepcopy(head).double()
        for obs, kind in ((recorded[:, i, :n], "recorded"), (random_obs, "random"), (beyond, "beyond the clip")):
            w = rng.dirichlet(np.ones(d), size=len(obs)).astype(np.float32)
            # the node's path: the decoder clips and pads, then AgentPolicy.step
            x = np.pad(np.clip(obs, low, high), ((0, 0), (0, agent.input_obs_dim - n)))
            expect = np.stack([agent.step(o, wi) for o, wi in zip(x, w)])
            got = session(obs, w)
            np.testing.assert_allclose(session.step(obs[0], w[0]), got[0], atol=1e-7, rtol=0)  # batch 1 = batch B
            with torch.no_grad():
                ref = agent_action(trunk64, head64, torch.from_numpy(x).double(), torch.from_numpy(w).double()).numpy()
                torch32 = agent_action(trunk, head, torch.from_numpy(x), torch.from_numpy(w)).numpy()
            err_onnx, err_numpy, err_torch = (np.abs(a - ref).max() for a in (got, expect, torch32))
            print(f"{task} agent {i}, {kind}: max |onnx - numpy| {np.abs(got - expect).max():.2e}; vs float64: onnx "
                  f"{err_onnx:.2e}, numpy step {err_numpy:.2e}, torch float32 {err_torch:.2e} ({len(obs)} observations)")
            if kind == "recorded":
                np.testing.assert_allclose(got, expect, atol=1e-5, rtol=0)
            assert err_onnx <= 10 * max(err_numpy, err_torch) + 2e-6, (kind, err_onnx, err_numpy, err_torch)


def test_onnx_refuses_a_file_that_does_not_match(tmp_path):
    from moma_ac.util.errors import MomaError
    path = shutil.copytree(REPO / "bundles" / "HalfCheetah-2x3", tmp_path / "b")
    entry = onnx_export.export_bundle(path)[0]
    with pytest.raises(MomaError, match="sha256"):
        onnx_agent.OnnxAgent(path / entry["file"], "0" * 64)
    (path / "agent_0.onnx").write_bytes(b"not onnx")
    with pytest.raises(MomaError, match="onnxruntime cannot load it"):
        onnx_agent.OnnxAgent(path / "agent_0.onnx")


def test_moma_export_onnx_writes_every_agent(tmp_path):
    args = ["--steps", "30", "--learning-starts", "10", "--batch-size", "8", "--coverage-omegas", "2",
            "--eval-episodes", "1", "--max-episode-steps", "10", "--out", tmp_path / "r", "--no-progress"]
    assert run_cli("moma-train", *args).returncode == 0
    out = run_cli("moma-export", tmp_path / "r", "--out", tmp_path / "b", "--onnx")
    assert out.returncode == 0, out.stderr
    assert "ONNX: agent_0.onnx, agent_1.onnx" in out.stdout
    manifest = bundle.read_manifest(tmp_path / "b")
    assert [a["onnx"]["file"] for a in manifest["agents"]] == ["agent_0.onnx", "agent_1.onnx"]


def test_moma_export_bundle_onnx_adds_onnx_to_a_shipped_bundle_and_keeps_its_weights(tmp_path):
    """`moma-export BUNDLE --onnx` (issue 41 item 5): a shipped bundle gets its ONNX files without a run; the
    weights, the recorded figures and every other file stay byte for byte; onnxruntime acts as the numpy policy."""
    import hashlib

    shipped = tmp_path / "Hopper-3x1"
    shutil.copytree(REPO / "bundles" / "Hopper-3x1", shipped)
    before = {p.name: hashlib.sha256(p.read_bytes()).hexdigest() for p in shipped.iterdir() if p.name != "manifest.json"}
    refused = run_cli("moma-export", shipped)  # a bundle without --onnx: nothing to do, said in one line
    assert refused.returncode == 2 and "takes --onnx only" in refused.stderr and len(refused.stderr.splitlines()) == 1
    out = run_cli("moma-export", shipped, "--onnx")
    assert out.returncode == 0 and not out.stderr.strip(), out.stderr
    manifest = bundle.read_manifest(shipped)
    assert [a["onnx"]["file"] for a in manifest["agents"]] == ["agent_0.onnx", "agent_1.onnx", "agent_2.onnx"]
    assert {p.name: hashlib.sha256(p.read_bytes()).hexdigest() for p in shipped.iterdir()
            if p.name in before} == before  # nothing it held was rewritten
    original = bundle.read_manifest(REPO / "bundles" / "Hopper-3x1")
    assert [{k: v for k, v in a.items() if k != "onnx"} for a in manifest["agents"]] == original["agents"]
    assert manifest["metrics"] == original["metrics"]
    rng = np.random.default_rng(0)
    for i in range(3):
        policy = bundle.load_agent(shipped, i)
        obs = rng.normal(size=(4, policy.spec.obs_dim)).astype(np.float32)
        omega = np.full((4, policy.omega_dim), 1.0 / policy.omega_dim, dtype=np.float32)
        onnx_policy = onnx_agent.OnnxAgent(shipped / f"agent_{i}.onnx")
        np.testing.assert_allclose(onnx_policy(obs, omega), policy(obs, omega), atol=1e-5)
