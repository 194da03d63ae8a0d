"""Learning tests that can fail: a short MOMA-TD3 run must beat three negative controls on the paper's EUM
and answer omega, and an interrupted run resumed from its checkpoint must finish with one metrics row per
evaluation."""
import json

import numpy as np
import pytest

from background import finished
from interrupted import assert_ended_alike, kill_after_checkpoints
from moma_ac.core.algos import make_config
from moma_ac.core.training import RunConfig, Trainer
from moma_ac.util.errors import MomaError


# Margins from measured runs (issue 40: `tests/helpers/learning_job.py` at seeds 0, 1, 2, 1 thread) on this project's
# AVX2-only machine: lscpu "AMD EPYC", flags avx avx2, no avx512, no amx (torch: AVX2); AMX figures of this config are
# not measured (no AMX machine in that session). Trained paper EUM 133.5 / 148.4 / 112.6 against the best control
# (the trained actor ignoring omega) 46.3 / 110.2 / 75.2 (margins 87.3 / 38.2 / 37.4), zero torque -0.1, uniform
# random -209 / -201 / -214; forward return at (1, 0) minus at (0, 1) 386 / 491 / 405; control cost at (0, 1) minus
# at (1, 0) 779 / 842 / 636. 181-207 s of CPU, 294-336 s wall at load average 21-36 on 2 cores beside a second run.
# The former config (batch 256: 295-345 s of CPU, 408-801 s wall at load 14-31) gave margins 42.0 / 54.6 / 61.3 here
# against 37.9 / 65.8 / 47.2 on an AMX machine (session 7): a different BLAS path moves a seed's EUM by about 35, so
# the EUM margin is half the worst seed's. Fewer updates failed at some seed: 28k at batch 128 with gamma 0.95, tau
# 0.01, relabelling 0.5 (margins 41.7 / -0.7 / 6.7), 22.5k at 64-64 batch 128 (-36.4 at seed 0); 15k steps at lr 3e-4
# fell below zero torque.
EUM_MARGIN = 20.0  # over the best control, per 200-step episode
FORWARD_MARGIN = 100.0  # forward return at (1, 0) minus at (0, 1)
COST_MARGIN = 200.0  # control cost (negative) at (0, 1) minus at (1, 0)


def learning_failures(cs: dict) -> list[str]:
    """What a learner that learned nothing cannot show; [] when the trained policy shows all of it. cs: per
    policy, its eum and its returns at the EUM omegas (tests/helpers/learning_job.py)."""
    eum = {k: v["eum"] for k, v in cs.items()}
    w = cs["trained"]["utility_weights"]
    at_speed, at_energy = np.array(cs["trained"]["utility_returns"])[[0, -1]]
    assert tuple(w[0]) == (1.0, 0.0) and tuple(w[-1]) == (0.0, 1.0)
    fails = [f"eum {eum['trained']:.1f} not above {name}'s {v:.1f} + {EUM_MARGIN}"
             for name, v in eum.items() if name != "trained" and not eum["trained"] > v + EUM_MARGIN]
    if not at_speed[0] > at_energy[0] + FORWARD_MARGIN:
        fails.append(f"forward return at (1, 0) {at_speed[0]:.1f} not above (0, 1)'s {at_energy[0]:.1f} + {FORWARD_MARGIN}")
    if not at_energy[1] > at_speed[1] + COST_MARGIN:
        fails.append(f"control cost at (0, 1) {at_energy[1]:.1f} not above (1, 0)'s {at_speed[1]:.1f} + {COST_MARGIN}")
    return fails


@pytest.mark.background("learning")
def test_short_moma_td3_learns_an_omega_conditioned_policy_that_no_control_can_fake():
    """tests/helpers/learning_job.py's run, seed 0, from the background (tests/helpers/background.py)."""
    cs = json.loads((finished("learning") / "result.json").read_text())
    assert learning_failures(cs) == [], {k: v["eum"] for k, v in cs.items()}
    # the same checks fail for each negative control put in the trained policy's place: the test can fail
    for name in ("zero torque", "uniform random", "omega ignored"):
        assert learning_failures({**cs, "trained": cs[name], name: cs["trained"]}), name


def test_resume_completes_run_without_duplicate_rows(tmp_path):
    out = str(tmp_path / "run")
    cfg = make_config("moma-td3", learning_starts=100, batch_size=32, hidden=(32, 32))
    common = dict(seed=1, out=out, eval_every_episodes=2, eval_weights=3, eval_episodes=1, task="Hopper-3x1",
                  max_episode_steps=50, checkpoint_every=60)
    first = Trainer(RunConfig(steps=300, **common), cfg, progress=False)
    first.train()
    rows_before = json.loads((tmp_path / "run" / "metrics.json").read_text())
    # the algorithm's settings are the run's: a resume with others is refused before it touches the run
    changed = make_config("moma-td3", learning_starts=100, batch_size=32, hidden=(32, 32), gamma=0.999, target_omegas=2)
    with pytest.raises(MomaError, match=r"gamma=0\.99, not 0\.999, target_omegas=1, not 2"):
        Trainer(RunConfig(steps=700, **common), changed, resume=True, progress=False)
    assert json.loads((tmp_path / "run" / "metrics.json").read_text()) == rows_before
    again = Trainer(RunConfig(steps=700, **common), cfg, resume=True, progress=False)
    assert again.state["step"] == 300 and again.algo.n_updates == first.algo.n_updates
    again.train()
    rows = json.loads((tmp_path / "run" / "metrics.json").read_text())
    steps = [r["step"] for r in rows]
    assert steps == sorted(set(steps)) and rows[: len(rows_before)] == rows_before and steps[-1] == 700
    episodes = [r["episode"] for r in rows]
    assert episodes == sorted(set(episodes))
    assert all(e % 2 == 0 for e in episodes if e not in (rows_before[-1]["episode"], rows[-1]["episode"]))
    csv_lines = (tmp_path / "run" / "metrics.csv").read_text().strip().splitlines()
    assert len(csv_lines) == len(rows) + 1


def test_training_episodes_draw_their_omega_from_the_preference_prior(tmp_path):
    # 400 two-step episodes of random actions: one omega per episode, stored with each transition
    def episode_omegas(alpha):
        run = RunConfig(steps=800, seed=0, out=str(tmp_path / f"run{len(alpha)}"), task="Hopper-3x1", max_episode_steps=2)
        trainer = Trainer(run, make_config("moma-td3", learning_starts=10_000, preference_alpha=alpha), progress=False)
        for _ in range(400):
            trainer.run_episode()
        return trainer.buffer.w[: trainer.buffer.size : 2, 0]

    uniform, prior = episode_omegas(()), episode_omegas((2, 4))
    assert abs(uniform.mean() - 1 / 2) < 0.05 and abs(uniform.var() - 1 / 12) < 0.015
    assert abs(prior.mean() - 1 / 3) < 0.05 and abs(prior.var() - 8 / 252) < 0.01


def test_a_run_killed_and_resumed_ends_bit_for_bit_like_the_run_never_interrupted(tmp_path, monkeypatch):
    """Killed mid-run (after its 2nd checkpoint, mid-episode), resumed from the checkpoint: same final weights
    (actor, critics, targets, Adam moments) and the same evaluations as the uninterrupted run, at 1 thread."""
    cfg = make_config("moma-td3", learning_starts=100, batch_size=32, hidden=(32, 32))
    common = dict(seed=3, steps=600, eval_every_episodes=4, eval_weights=3, utility_weights=3, eval_episodes=1,
                  task="Hopper-3x1", max_episode_steps=60, checkpoint_every=100, threads=1)
    whole = Trainer(RunConfig(out=str(tmp_path / "whole"), **common), cfg, progress=False)
    whole.train()

    killed = Trainer(RunConfig(out=str(tmp_path / "killed"), **common), cfg, progress=False)
    step = kill_after_checkpoints(killed, monkeypatch)  # the process dies during the episode after its 2nd checkpoint
    assert 0 < step < common["steps"]
    resumed = Trainer(RunConfig(out=str(tmp_path / "killed"), **common), cfg, resume=True, progress=False)
    assert resumed.state["step"] == step
    resumed.train()
    assert_ended_alike(whole, resumed, tmp_path / "killed" / "metrics.json")
