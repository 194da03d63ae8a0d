import copy

import numpy as np
import pytest
import torch

from conftest import random_batch
from moma_ac.core.algos import make_algo, make_config
from moma_ac.core.algos.moma_td3 import joint_actions_per_agent, objective_weights, pick_target, relabel_preferences
from moma_ac.core.buffer import ReplayBuffer
from moma_ac.core import testbed
from moma_ac.util.errors import MomaError
from types import SimpleNamespace

SPEC = SimpleNamespace(obs_dim=5, act_dims=(2, 2, 2), n_objectives=2)


def small(name="moma-td3", **kw):
    torch.manual_seed(0)
    return make_algo(name, SPEC, make_config(name, hidden=(32, 32), **kw), generator=torch.Generator().manual_seed(0))


def test_pick_target_takes_lower_scalarised_twin_as_a_vector():
    q = torch.tensor([[[10.0, 0.0], [1.0, 1.0]],     # critic 1
                      [[0.0, 9.0], [5.0, 5.0]]])     # critic 2
    w = torch.tensor([[0.5, 0.5], [0.5, 0.5]])
    # row 0: w.q1 = 5, w.q2 = 4.5 -> critic 2 whole vector (0, 9), although its 2nd entry is larger
    # row 1: w.q1 = 1, w.q2 = 5 -> critic 1
    assert torch.equal(pick_target(q, w), torch.tensor([[0.0, 9.0], [1.0, 1.0]]))
    w2 = torch.tensor([[1.0, 0.0], [1.0, 0.0]])
    assert torch.equal(pick_target(q, w2), torch.tensor([[0.0, 9.0], [1.0, 1.0]]))
    w3 = torch.tensor([[0.0, 1.0], [0.0, 1.0]])
    assert torch.equal(pick_target(q, w3), torch.tensor([[10.0, 0.0], [1.0, 1.0]]))


def test_td_target_with_constant_critics():
    algo = small()
    with torch.no_grad():
        for layer in (*algo.critics_target.layers, algo.critics_target.out):
            layer.weight.zero_()
        algo.critics_target.out.bias[0, 0] = torch.tensor([1.0, 5.0])
        algo.critics_target.out.bias[1, 0] = torch.tensor([3.0, 2.0])
    b = random_batch(3, 5, 2, 2, B=4)
    b["w"] = torch.tensor([[0.5, 0.5], [1.0, 0.0], [0.5, 0.5], [0.0, 1.0]])
    b["terminated"] = torch.tensor([0.0, 0.0, 1.0, 0.0])
    y = algo.td_target(b)
    g = algo.cfg.gamma
    expect = b["reward"] + g * torch.tensor([[3.0, 2.0], [1.0, 5.0], [0.0, 0.0], [3.0, 2.0]])
    torch.testing.assert_close(y, expect)


def test_joint_actions_replace_only_own_slot():
    pi = torch.full((4, 3, 2), 7.0)
    buf = torch.zeros(4, 3, 2)
    j = joint_actions_per_agent(pi, buf)
    for i in range(3):
        assert (j[i, :, i] == 7).all()
        assert (j[i, :, [k for k in range(3) if k != i]] == 0).all()


def test_actor_loss_gradient_reaches_only_own_head_and_trunk():
    algo = small()
    b = random_batch(3, 5, 2, 2)
    losses = algo.per_agent_actor_losses(b)
    for i in range(3):
        grads = torch.autograd.grad(losses[i], list(algo.actor.parameters()), retain_graph=True, allow_unused=True)
        named = dict(zip([n for n, _ in algo.actor.named_parameters()], grads))
        for name, g in named.items():
            if name.startswith("trunk"):
                assert g is not None and g.abs().sum() > 0
            elif name.startswith(f"heads.{i}."):
                assert g is not None and g.abs().sum() > 0
            else:
                assert g is None or g.abs().sum() == 0, name
    torch.testing.assert_close(algo.actor_loss(b), losses.sum())


def test_actor_loss_uses_buffer_actions_of_other_agents():
    algo = small()
    b = random_batch(3, 5, 2, 2)
    base = algo.per_agent_actor_losses(b).detach()
    b2 = dict(b, actions=b["actions"].clone())
    b2["actions"][:, 0] = -b2["actions"][:, 0]  # change agent 0's buffer action
    moved = algo.per_agent_actor_losses(b2).detach()
    assert torch.equal(moved[0], base[0])  # agent 0's own term uses pi_0, not its buffer action
    assert not torch.equal(moved[1], base[1]) and not torch.equal(moved[2], base[2])


def test_joint_actor_loss_is_the_per_agent_sum_with_partners_acting_by_the_current_policy():
    algo = small(actor_partner_actions="policy")
    b = random_batch(3, 5, 2, 2)
    params = list(algo.actor.parameters())
    joint = torch.autograd.grad(algo.actor_loss(b), params)
    with torch.no_grad():
        current = algo.actor(b["obs"], b["w"])
    per_agent = torch.autograd.grad(algo.per_agent_actor_losses(dict(b, actions=current)).sum(), params)
    for g_joint, g_sum in zip(joint, per_agent):
        torch.testing.assert_close(g_joint, g_sum)
    # and it ignores the buffer's actions, which the paper's loss does not
    flipped = dict(b, actions=-b["actions"])
    torch.testing.assert_close(algo.actor_loss(flipped), algo.actor_loss(b))
    paper = small()
    assert not torch.equal(paper.actor_loss(flipped), paper.actor_loss(b))


def test_update_delays_actor_and_soft_updates_targets():
    algo = small()
    b = random_batch(3, 5, 2, 2)
    actor0 = copy.deepcopy(algo.actor.state_dict())
    tgt0 = copy.deepcopy(algo.actor_target.state_dict())
    out = algo.update(b)
    assert "actor_loss" not in out  # policy_frequency 2: first update trains critics only
    assert all(torch.equal(actor0[k], v) for k, v in algo.actor.state_dict().items())
    out = algo.update(b)
    assert "actor_loss" in out
    tau = algo.cfg.tau
    for k, v in algo.actor_target.state_dict().items():
        torch.testing.assert_close(v, (1 - tau) * tgt0[k] + tau * algo.actor.state_dict()[k])


def test_ddpg_is_single_critic_every_step_no_target_noise():
    algo = small("moma-ddpg")
    assert algo.critics.n_critics == 1 and algo.cfg.policy_frequency == 1 and algo.cfg.policy_noise == 0
    b = random_batch(3, 5, 2, 2)
    assert "actor_loss" in algo.update(b)
    torch.testing.assert_close(algo.td_target(b), algo.td_target(b))  # deterministic: no noise


def test_fused_twins_match_separate_evaluation():
    algo = small()
    x = torch.randn(7, algo.critics.layers[0].weight.shape[1])
    both = algo.critics(x)
    first = algo.critics(x, members=1)
    torch.testing.assert_close(both[0], first[0])
    assert not torch.allclose(both[0], both[1])  # independently initialised


def test_padded_action_slots_stay_zero():
    spec = SimpleNamespace(obs_dim=4, act_dims=(1, 3), n_objectives=2)
    algo = make_algo("moma-td3", spec, make_config("moma-td3", hidden=(16,)))
    a = algo.act(torch.randn(5, 2, 4), torch.full((5, 2), 0.5), noise_std=0.5)
    assert (a[:, 0, 1:] == 0).all() and (a.abs() <= 1).all()


def test_config_validation():
    with pytest.raises(MomaError, match="tau"):
        make_config("moma-td3", tau=0.0)
    with pytest.raises(MomaError, match="unknown moma-td3 hyperparameters"):
        make_config("moma-td3", nope=1)


def test_relabel_replaces_only_the_chosen_rows_with_simplex_points():
    b = random_batch(3, 5, 2, 2, B=10)
    assert relabel_preferences(b, 0.0, torch.Generator().manual_seed(0)) is b
    out = relabel_preferences(b, 0.5, torch.Generator().manual_seed(0))
    new = out["w"][:5]
    assert torch.equal(out["w"][5:], b["w"][5:]) and not torch.equal(new, b["w"][:5])
    assert (new >= 0).all() and torch.allclose(new.sum(1), torch.ones(5))
    assert all(torch.equal(out[k], b[k]) for k in b if k != "w")
    again = relabel_preferences(b, 0.5, torch.Generator().manual_seed(0))
    assert torch.equal(again["w"], out["w"])  # reproducible from the algorithm's generator
    # many draws: the first coordinate is uniform on [0, 1] (Dirichlet(1, 1)), mean 1/2, variance 1/12
    many = relabel_preferences({"w": torch.zeros(20000, 2)}, 1.0, torch.Generator().manual_seed(1))["w"][:, 0]
    assert abs(many.mean().item() - 0.5) < 0.01 and abs(many.var().item() - 1 / 12) < 0.005


def test_relabel_draws_from_the_preference_prior():
    b = random_batch(3, 5, 2, 2, B=10)
    uniform = relabel_preferences(b, 0.5, torch.Generator().manual_seed(0))
    ones = relabel_preferences(b, 0.5, torch.Generator().manual_seed(0), alpha=(1, 1))
    assert torch.equal(uniform["w"], ones["w"])  # alpha = (1, 1) is the default, draw for draw
    # Dirichlet(2, 4): first coordinate Beta(2, 4), mean 1/3, variance 2*4 / (6^2 * 7)
    many = relabel_preferences({"w": torch.zeros(20000, 2)}, 1.0, torch.Generator().manual_seed(1), alpha=(2, 4))["w"]
    assert torch.allclose(many.sum(1), torch.ones(20000))
    assert abs(many[:, 0].mean().item() - 1 / 3) < 0.01 and abs(many[:, 0].var().item() - 8 / 252) < 0.003


def test_the_uniform_mixture_trains_the_extremes_the_prior_starves():
    """--preference-uniform U: each omega uniform with probability U, else Dirichlet(alpha); U = 0 draws, draw for
    draw, what it drew before the option existed (runs and their resumes stay bit-exact)."""
    from moma_ac.deploy.omega import sample_simplex
    b = {"w": torch.zeros(20000, 2)}
    for draw in (lambda u: relabel_preferences(b, 1.0, torch.Generator().manual_seed(1), (2, 4), u)["w"][:, 0].numpy(),
                 lambda u: sample_simplex(np.random.default_rng(1), 2, size=20000, alpha=(2, 4), uniform=u)[:, 0]):
        prior, mixed = draw(0.0), draw(0.25)
        # P(omega_0 > 0.95): Beta(2, 4) ~1.5e-5; uniform 0.05, so the mixture 0.25 * 0.05 = 0.0125
        assert (prior > 0.95).mean() < 0.001 and abs((mixed > 0.95).mean() - 0.0125) < 0.004
        assert abs(mixed.mean() - (0.75 / 3 + 0.25 / 2)) < 0.01  # the mixture's mean
    assert torch.equal(relabel_preferences(b, 1.0, torch.Generator().manual_seed(1), (2, 4))["w"],
                       relabel_preferences(b, 1.0, torch.Generator().manual_seed(1), (2, 4), 0.0)["w"])
    rng_a, rng_b = np.random.default_rng(3), np.random.default_rng(3)
    assert np.array_equal(rng_a.dirichlet([2.0, 4.0]).astype(np.float32), sample_simplex(rng_b, 2, alpha=(2, 4)))
    single = sample_simplex(np.random.default_rng(4), 2, alpha=(2, 4), uniform=0.5)
    assert single.shape == (2,) and abs(single.sum() - 1) < 1e-6


def test_the_uniform_mixture_needs_a_prior_and_a_fraction_below_one():
    spec = testbed.task_spec("HalfCheetah-2x3")
    for alpha, u, needle in (((), 0.25, "give preference_alpha too"), ((2, 4), 1.0, "fraction in"),
                             ((2, 4), -0.1, "fraction in")):
        with pytest.raises(MomaError, match=needle):
            make_algo("moma-td3", spec, make_config("moma-td3", preference_alpha=alpha, preference_uniform=u))
    make_algo("moma-td3", spec, make_config("moma-td3", preference_alpha=(2, 4), preference_uniform=0.25))


def test_preference_prior_must_be_one_positive_integer_per_objective():
    spec = testbed.task_spec("HalfCheetah-2x3")
    for bad in ((2,), (2, 0), (2, 4, 1)):
        with pytest.raises(MomaError, match="preference_alpha"):
            make_algo("moma-td3", spec, make_config("moma-td3", preference_alpha=bad))
    make_algo("moma-td3", spec, make_config("moma-td3", preference_alpha=(2, 4)))


def test_update_trains_on_relabelled_preferences():
    b = random_batch(3, 5, 2, 2, B=16)
    seen = []
    algo = small(preference_relabel=1.0)
    # (Q [C, B, d], loss) of the batch the update trains on
    algo.critic_values_and_loss = lambda batch: seen.append(batch["w"]) or (torch.zeros(2, 16, 2),
                                                                             torch.zeros((), requires_grad=True))
    algo.update(b)
    assert not torch.equal(seen[0], b["w"]) and torch.allclose(seen[0].sum(1), torch.ones(16))


def test_relabel_prior_uniform_relabels_from_the_whole_simplex_while_episodes_keep_their_prior():
    """--relabel-prior uniform: the update's relabelled omegas are uniform (omega_0 mean 1/2) whatever the episodes'
    Dirichlet(2, 4) prior (mean 1/3); the default draws the relabelled rows from the episodes' prior, as before."""
    b = random_batch(3, 5, 2, 2, B=4096)
    for relabel_prior, mean in (("training", 1 / 3), ("uniform", 1 / 2)):
        seen = []
        algo = small(preference_relabel=1.0, preference_alpha=(2, 4), relabel_prior=relabel_prior)
        algo.critic_values_and_loss = lambda batch: seen.append(batch["w"]) or (torch.zeros(2, 4096, 2),
                                                                                 torch.zeros((), requires_grad=True))
        algo.update(b)
        assert abs(seen[0][:, 0].mean().item() - mean) < 0.02, relabel_prior
    with pytest.raises(MomaError, match="relabel_prior"):
        make_config("moma-td3", relabel_prior="episodes")


def test_objective_norm_weights_each_objective_by_inverse_reward_variance():
    reward = torch.stack([torch.linspace(-10, 10, 64), torch.linspace(-1, 1, 64)], 1)  # var ratio 100
    w = objective_weights(reward, "reward-std")
    torch.testing.assert_close(w.mean(), torch.tensor(1.0))
    torch.testing.assert_close(w[1] / w[0], torch.tensor(100.0))
    assert objective_weights(reward, "none") is None
    # the critic loss is the weighted sum of per-objective squared errors
    b = random_batch(3, 5, 2, 2, B=64)
    b["reward"] = reward
    plain, normed = small(), small(objective_norm="reward-std")
    y = plain.td_target(b)  # same init and generator seed -> same target noise in both
    q = plain.critics(plain.critics.inputs(b["obs"], b["actions"], b["w"]))
    sq = ((q - y) ** 2).mean(1).sum(0)  # [d]: per objective, summed over critics
    torch.testing.assert_close(normed.critic_loss(b), (sq * w).sum(), rtol=1e-5, atol=1e-5)
    with pytest.raises(MomaError, match="objective_norm"):
        make_config("moma-td3", objective_norm="max")
    with pytest.raises(MomaError, match="preference_relabel"):
        make_config("moma-td3", preference_relabel=1.5)
    with pytest.raises(MomaError, match="actor_partner_actions"):
        make_config("moma-td3", actor_partner_actions="mine")


def test_replay_buffer_wraps_and_round_trips():
    buf = ReplayBuffer(5, 2, 3, 1, 2)
    for t in range(7):
        buf.add(np.full((2, 3), t), np.full((2, 1), t), [t, -t], np.full((2, 3), t + 1), t == 6, [0.5, 0.5])
    assert buf.size == 5 and buf.pos == 2
    assert sorted(buf.reward[:, 0]) == [2, 3, 4, 5, 6]
    s = buf.sample(64, np.random.default_rng(0))
    assert s["obs"].shape == (64, 2, 3) and s["w"].shape == (64, 2)
    assert torch.equal(s["next_obs"], s["obs"] + 1)
    other = ReplayBuffer(5, 2, 3, 1, 2)
    other.load_state_dict(buf.state_dict())
    assert np.array_equal(other.obs, buf.obs) and other.pos == buf.pos


def test_bf16_update_runs_hidden_layers_in_bf16_and_keeps_outputs_fp32():
    algo = small(update_precision="bfloat16")
    b = random_batch(3, 5, 2, 2, B=64)
    seen = []
    hook = torch.nn.modules.module.register_module_forward_hook(lambda m, i, o: seen.append((type(m).__name__, o.dtype)))
    try:
        with algo.precision():
            q = algo.critics(algo.critics.inputs(b["obs"], b["actions"], b["w"]))
            pi = algo.actor(b["obs"], b["w"])
    finally:
        hook.remove()
    assert q.dtype == pi.dtype == torch.float32  # Q values and actions leave the networks in fp32
    assert ("Linear", torch.bfloat16) in seen  # the actor trunk's matmuls ran in bf16
    assert all(p.dtype == torch.float32 for p in (*algo.actor.parameters(), *algo.critics.parameters()))
    for _ in range(2):
        out = algo.update(b)
    assert np.isfinite(out["critic_loss"]) and np.isfinite(out["actor_loss"])
    with pytest.raises(MomaError, match="update_precision"):
        make_config("moma-td3", update_precision="float16")


@pytest.mark.parametrize("precision", ["float32", "bfloat16"])
def test_critic_regression_converges_in_both_precisions(precision):
    """Terminal transitions with a fixed reward vector: the critics must learn it in bf16 as in fp32."""
    algo = small(update_precision=precision, policy_frequency=10**9, learning_rate=3e-3)
    b = random_batch(3, 5, 2, 2, B=128)
    b["reward"] = torch.tensor([300.0, -4.0]).expand(128, 2).clone()
    b["terminated"] = torch.ones(128)
    for _ in range(1500):
        algo.update(b)
    q = algo.critics(algo.critics.inputs(b["obs"], b["actions"], b["w"]))  # fp32 evaluation
    err = (q - b["reward"]).abs().mean((0, 1))
    assert err[0] < 3.0 and err[1] < 0.2, err  # 1% and 5%; an unlearnt critic is off by 300 and 4


def constant_actor(actor, value: float) -> None:
    """Every head outputs tanh^-1-free constant `value` on its real slots: zero weights, head bias atanh(value)."""
    with torch.no_grad():
        for p in actor.parameters():
            p.zero_()
        for head in actor.heads:
            head.bias.fill_(float(np.arctanh(value)))


def recorded_next_actions(algo, b, monkeypatch) -> torch.Tensor:
    """The next actions td_target feeds the target critics (VectorCritics.inputs wrapped to record them)."""
    from moma_ac.core.algos import moma_td3
    seen, original = [], moma_td3.VectorCritics.inputs
    monkeypatch.setattr(moma_td3.VectorCritics, "inputs", staticmethod(lambda o, a, w: seen.append(a) or original(o, a, w)))
    algo.td_target(b)
    monkeypatch.setattr(moma_td3.VectorCritics, "inputs", staticmethod(original))
    return seen[0]


def test_target_policy_smoothing_uses_the_target_actor_with_clipped_masked_clamped_noise(monkeypatch):
    spec = SimpleNamespace(obs_dim=5, act_dims=(2, 1, 2), n_objectives=2)  # agent 1 has a padded slot
    algo = make_algo("moma-td3", spec, make_config("moma-td3", hidden=(8,), policy_noise=10.0, noise_clip=0.5),
                     generator=torch.Generator().manual_seed(0))
    constant_actor(algo.actor, -0.6)  # online and target actors differ: the test tells them apart
    constant_actor(algo.actor_target, 0.8)
    b = random_batch(3, 5, 2, 2, B=512)
    a = recorded_next_actions(algo, b, monkeypatch)
    real = algo.action_mask.bool().expand_as(a)
    assert torch.all(a[~real] == 0)  # padded slots: no noise, still zero
    v = a[real]
    assert torch.all((v >= 0.3 - 1e-6) & (v <= 1.0))  # 0.8 + noise clipped to +-0.5, clamped to [-1, 1]
    assert (v == 1.0).float().mean() > 0.4 and torch.isclose(v, torch.tensor(0.3)).float().mean() > 0.4  # std 10: clip
    algo0 = make_algo("moma-td3", spec, make_config("moma-td3", hidden=(8,), policy_noise=0.0), generator=torch.Generator())
    constant_actor(algo0.actor, -0.6)
    constant_actor(algo0.actor_target, 0.8)
    a0 = recorded_next_actions(algo0, b, monkeypatch)
    torch.testing.assert_close(a0[real], torch.full_like(a0[real], 0.8))  # the target actor's action, not the online one


def test_envelope_target_follows_the_best_candidate_policy_under_the_rows_omega():
    """--target-omegas K: a row's next value is, of K candidates (its own omega and K-1 other rows' omegas), the
    pessimistic value vector Q'(o', pi'(o', w_k), w_k) whose utility under the row's own omega is highest: never
    below the paper's target (K = 1) in that utility, above it where another omega's policy does better."""
    from moma_ac.core.networks import VectorCritics
    B, K = 64, 3
    algo, paper = small(target_omegas=K, policy_noise=0.0), small(policy_noise=0.0)  # the same networks
    b = random_batch(3, 5, 2, 2, B=B)
    start = algo.generator.get_state()
    y = algo.td_target(b)
    algo.generator.set_state(start)  # the candidates' permutations, drawn again
    candidates = [b["w"]] + [b["w"][torch.randperm(B, generator=algo.generator)] for _ in range(K - 1)]
    with torch.no_grad():
        values = torch.stack([pick_target(algo.critics_target(VectorCritics.inputs(
            b["next_obs"], algo.actor_target(b["next_obs"], wk), wk)), b["w"]) for wk in candidates])  # [K, B, d]
    best = (values * b["w"]).sum(-1).argmax(0)
    expect = b["reward"] + algo.cfg.gamma * (1 - b["terminated"]).unsqueeze(1) * values[best, torch.arange(B)]
    torch.testing.assert_close(y, expect)
    assert (best > 0).any() and (best == 0).any()  # both kinds of rows occur in this batch
    gain = ((y - paper.td_target(b)) * b["w"]).sum(-1)
    chosen = torch.stack(candidates)[best, torch.arange(B)]
    other = (chosen != b["w"]).any(-1) & (b["terminated"] == 0)  # rows that follow another omega's policy
    assert (gain >= -1e-5).all() and other.any() and (gain[other] > 0).all()
    with pytest.raises(MomaError, match="target_omegas"):
        make_config("moma-td3", target_omegas=0)


def test_critic_targets_soft_update_with_tau_on_the_policy_frequency_schedule():
    algo = small()
    b = random_batch(3, 5, 2, 2)
    tgt0 = copy.deepcopy(algo.critics_target.state_dict())
    algo.update(b)  # a critic-only update: the targets do not move
    assert all(torch.equal(tgt0[k], v) for k, v in algo.critics_target.state_dict().items())
    algo.update(b)  # the delayed update: targets move by tau towards the critics
    tau, now = algo.cfg.tau, algo.critics.state_dict()
    for k, v in algo.critics_target.state_dict().items():
        torch.testing.assert_close(v, (1 - tau) * tgt0[k] + tau * now[k])
        assert not torch.equal(v, tgt0[k])


def test_buffer_stores_termination_not_truncation_and_td_target_bootstraps_at_the_time_limit(tmp_path):
    from moma_ac.core.training import RunConfig, Trainer
    # HalfCheetah never terminates: 3 episodes cut by the 20-step limit store terminated = 0 everywhere
    run = RunConfig(task="HalfCheetah-2x3", steps=60, max_episode_steps=20, out=str(tmp_path / "hc"),
                    eval_every_episodes=10 ** 6, eval_weights=1, eval_episodes=1, utility_weights=1)
    t = Trainer(run, make_config("moma-td3", learning_starts=10 ** 6), progress=False)
    t.train()
    assert t.state["episode"] == 3 and t.buffer.size == 60 and not t.buffer.terminated[:60].any()
    # Hopper under random actions falls: exactly the last transition of each fallen episode is flagged
    run = RunConfig(task="Hopper-3x1", steps=400, max_episode_steps=1000, out=str(tmp_path / "hop"),
                    eval_every_episodes=10 ** 6, eval_weights=1, eval_episodes=1, utility_weights=1)
    t = Trainer(run, make_config("moma-td3", learning_starts=10 ** 6), progress=False)
    t.train()
    flags = t.buffer.terminated[: t.buffer.size]
    assert flags.sum() == t.state["episode"] - (0 if flags[-1] else 1) and flags.sum() >= 2
    # the target of a truncated row bootstraps (gamma * Q'), a terminated row's does not
    algo = small()
    with torch.no_grad():
        for layer in (*algo.critics_target.layers, algo.critics_target.out):
            layer.weight.zero_()
        algo.critics_target.out.bias.fill_(7.0)
    bt = random_batch(3, 5, 2, 2, B=2)
    bt["terminated"] = torch.tensor([0.0, 1.0])  # row 0: cut by the time limit (stored 0), row 1: fell
    y = algo.td_target(bt)
    torch.testing.assert_close(y, bt["reward"] + torch.tensor([[7.0 * algo.cfg.gamma] * 2, [0.0, 0.0]]))
