"""IND MO-TD3: no parameter shared between agents, and with one agent exactly MOMA-TD3."""
from types import SimpleNamespace

import torch

from conftest import random_batch
from moma_ac.core.algos import make_algo, make_config


def build(name, spec, seed=0):
    torch.manual_seed(seed)
    return make_algo(name, spec, make_config(name, hidden=(32, 32)), generator=torch.Generator().manual_seed(seed))


def test_no_parameter_is_shared_and_agent0_step_leaves_agent1_unchanged():
    spec = SimpleNamespace(obs_dim=5, act_dims=(2, 2), n_objectives=2)
    ind = build("ind-td3", spec)
    ids = [{id(p) for m in l.modules().values() for p in m.parameters()} for l in ind.learners]
    assert ids[0].isdisjoint(ids[1])
    before = [p.clone() for m in ind.learners[1].modules().values() for p in m.parameters()]
    b = random_batch(2, 5, 2, 2)
    for _ in range(2):  # critic step, then actor + target step
        ind.learners[0].update(ind.local_batch(b, 0))
    after = [p for m in ind.learners[1].modules().values() for p in m.parameters()]
    assert all(torch.equal(x, y) for x, y in zip(before, after))
    assert ind.learners[0].n_updates == 2 and ind.learners[1].n_updates == 0


def test_local_batch_holds_only_own_inputs():
    spec = SimpleNamespace(obs_dim=5, act_dims=(2, 1), n_objectives=2)
    ind = build("ind-td3", spec)
    b = random_batch(2, 5, 2, 2)
    lb = ind.local_batch(b, 1)
    assert torch.equal(lb["obs"][:, 0], b["obs"][:, 1]) and lb["obs"].shape[1] == 1
    assert lb["actions"].shape[1:] == (1, 1) and torch.equal(lb["actions"][:, 0, 0], b["actions"][:, 1, 0])


def test_single_agent_ind_is_moma_td3():
    spec = SimpleNamespace(obs_dim=6, act_dims=(3,), n_objectives=2)
    ind, moma = build("ind-td3", spec, seed=5), build("moma-td3", spec, seed=5)
    b = random_batch(1, 6, 3, 2)
    for _ in range(4):
        ind.update(b)
        moma.update(b)
    for (k, m1), m2 in zip(ind.learners[0].modules().items(), moma.modules().values()):
        for p1, p2 in zip(m1.parameters(), m2.parameters()):
            assert torch.equal(p1, p2), k
