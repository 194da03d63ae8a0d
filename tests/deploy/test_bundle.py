import json

import numpy as np
import pytest
import torch

from moma_ac.deploy import bundle
from moma_ac.deploy.bundle import BundleError


def test_round_trip_bit_identical_to_training_actor(actor_and_bundle, cheetah_spec):
    """A loaded agent's torch modules (core's agent_modules, what moma-eval runs) on its prepared inputs are the
    training actor bit for bit; its numpy call (deploy: no torch) agrees to float32 round-off."""
    from moma_ac.core.networks import agent_action, agent_modules
    actor, path = actor_and_bundle
    g = torch.Generator().manual_seed(1)
    obs = torch.randn(64, cheetah_spec.obs_dim, generator=g)
    w = torch.distributions.Dirichlet(torch.ones(2)).sample((64,))
    for i in range(cheetah_spec.n_agents):
        agent = bundle.load_agent(path, i)
        x, wi, _ = agent.inputs(obs.numpy(), w.numpy())
        trunk, head = agent_modules(agent)
        with torch.no_grad():
            ours = agent_action(trunk, head, torch.from_numpy(x), torch.from_numpy(wi)).numpy()
            ref = actor.forward_agent(obs, w, i).numpy()
            full = actor(obs.unsqueeze(1).expand(-1, cheetah_spec.n_agents, -1), w)[:, i].numpy()
        assert np.array_equal(ours, ref)  # bit-identical
        np.testing.assert_allclose(ours, full, atol=1e-6)  # the batched training forward agrees to fp error
        called = agent(obs.numpy(), w.numpy())
        assert called.dtype == np.float32
        np.testing.assert_allclose(called, ref, rtol=0, atol=2e-6)  # numpy's GEMM: float32 round-off
        assert agent.spec == cheetah_spec.agents[i]


def test_single_observation_and_unpadded_input(actor_and_bundle, cheetah_spec):
    _, path = actor_and_bundle
    agent = bundle.load_agent(path, 1)
    obs = np.random.default_rng(0).normal(size=cheetah_spec.agents[1].obs_dim)
    a = agent(obs, [0.3, 0.7])
    assert a.shape == (3,) and np.all(np.abs(a) <= 1)


def test_node_step_path_equals_the_checked_call_to_float32_round_off(actor_and_bundle, cheetah_spec):
    _, path = actor_and_bundle
    agent = bundle.load_agent(path, 0)
    rng = np.random.default_rng(3)
    for _ in range(20):  # repeated calls reuse the preallocated buffers: no state leaks between steps
        obs = rng.normal(size=agent.input_obs_dim).astype(np.float32)
        w = rng.dirichlet([1, 1]).astype(np.float32)
        fast = agent.step(obs, w)
        assert fast.dtype == np.float32 and fast.shape == (cheetah_spec.agents[0].act_dim,)
        np.testing.assert_allclose(fast, agent(obs, w), rtol=0, atol=2e-6)
        assert not np.array_equal(fast, agent(obs, 1 - w))  # omega is an input of the step path
    first = agent.step(obs, w)
    kept = first.copy()
    agent.step(np.zeros_like(obs), w)
    assert np.array_equal(first, kept)  # an answer is not overwritten by the next step


def test_per_message_team_policy_is_the_nodes_step(actor_and_bundle, cheetah_spec):
    _, path = actor_and_bundle
    team = bundle.load_team(path)
    rng = np.random.default_rng(4)
    obs = rng.normal(size=(3, cheetah_spec.n_agents, team[0].input_obs_dim)).astype(np.float32)
    w = rng.dirichlet([1, 1], size=3).astype(np.float32)
    got = bundle.team_policy(team, per_message=True)(obs, w)
    for b in range(3):
        for i, agent in enumerate(team):
            assert np.array_equal(got[b, i, : agent.spec.act_dim], agent.step(obs[b, i], w[b]))
    np.testing.assert_allclose(got, bundle.team_policy(team)(obs, w), rtol=0, atol=2e-6)


def test_agent_file_holds_only_trunk_and_own_head(actor_and_bundle):
    from safetensors.torch import load_file
    _, path = actor_and_bundle
    keys = set(load_file(str(path / "agent_0.safetensors")))
    assert keys == {"trunk.0.weight", "trunk.0.bias", "trunk.2.weight", "trunk.2.bias", "head.weight", "head.bias"}


def test_load_agent_reads_only_its_own_file(actor_and_bundle):
    _, path = actor_and_bundle
    (path / "agent_1.safetensors").unlink()
    bundle.load_agent(path, 0)  # agent 0 never needs agent 1's weights
    with pytest.raises(BundleError, match="missing weights file 'agent_1.safetensors'"):
        bundle.load_agent(path, 1)


def _edit_manifest(path, fn):
    m = json.loads((path / "manifest.json").read_text())
    fn(m)
    (path / "manifest.json").write_text(json.dumps(m))


@pytest.mark.parametrize("case,msg", [
    ("wrong_sha", "sha256 does not match"),
    ("version", "format_version 99 is not supported"),
    ("index", "mismatched agent index"),
    ("out_of_range", "agent index 5 does not exist"),
    ("not_json", "not valid JSON"),
    ("no_manifest", "has no manifest.json"),
    ("truncated", "not a valid safetensors file"),
    ("pickle", "not a valid safetensors file"),
    ("other_task", "trained for task 'HalfCheetah-2x3', not 'Hopper-3x1'"),
    ("shape", "do not match the manifest's network"),
])
def test_bad_bundles_are_refused_with_one_clear_message(actor_and_bundle, case, msg):
    _, path = actor_and_bundle
    idx, task = 0, None
    f = path / "agent_0.safetensors"
    if case == "wrong_sha":
        _edit_manifest(path, lambda m: m["agents"][0].update(sha256="0" * 64))
    elif case == "version":
        _edit_manifest(path, lambda m: m.update(format_version=99))
    elif case == "index":
        _edit_manifest(path, lambda m: m["agents"][0].update(index=1))
    elif case == "out_of_range":
        idx = 5
    elif case == "not_json":
        (path / "manifest.json").write_text("{ nope")
    elif case == "no_manifest":
        (path / "manifest.json").unlink()
    elif case in ("truncated", "pickle"):
        data = f.read_bytes()[:100] if case == "truncated" else None
        if case == "pickle":
            torch.save({"w": torch.zeros(3)}, f)  # a .pt pickle renamed as safetensors
            data = f.read_bytes()
        f.write_bytes(data)
        _edit_manifest(path, lambda m: m["agents"][0].update(sha256=bundle.sha256(data)))
    elif case == "other_task":
        task = "Hopper-3x1"
    elif case == "shape":
        _edit_manifest(path, lambda m: m["network"].update(hidden=[32, 32]))
    with pytest.raises(BundleError, match=msg) as e:
        bundle.load_agent(path, idx, task_id=task)
    assert "\n" not in str(e.value)


def test_export_replaces_atomically(actor_and_bundle, cheetah_spec):
    actor, path = actor_and_bundle
    with torch.no_grad():
        actor.heads[0].bias.add_(1.0)
    bundle.export(actor, cheetah_spec, path, algorithm="moma-td3", steps=1, seed=3)
    assert bundle.read_manifest(path)["training"]["steps"] == 1
    assert not any(p.name.endswith(".tmp") or p.name.endswith(".old") for p in path.parent.iterdir())
    bundle.load_agent(path, 0)
