"""Learning tests that can fail: a short MOMA-TD3 run must beat a random policy's coverage set, and
an interrupted run resumed from its checkpoint must finish with one metrics row per evaluation."""
import json

from moma_ac.algos import make_config
from moma_ac.evaluation import evaluate, random_policy
from moma_ac.training import RunConfig, Trainer

SHORT = dict(task="HalfCheetah-2x3", eval_weights=11, eval_episodes=2, max_episode_steps=200)


def test_short_moma_td3_beats_random_policy(tmp_path):
    # 10k steps of 200-step episodes (50 omegas), 2k random steps: ~1 min on 2 cores.
    run = RunConfig(steps=10_000, seed=0, out=str(tmp_path / "run"), eval_every_episodes=1000, **SHORT)
    row = Trainer(run, make_config("moma-td3", learning_starts=2000), progress=False).train()
    rand = evaluate(random_policy(3, 2, seed=0), "HalfCheetah-2x3", 11, 2, max_episode_steps=200).metrics()
    # Measured: trained EUM -9 / HV 1.00e6, random EUM -198 / HV 0.61e6 (seed 0).
    assert row["eum"] > rand["eum"] + 100, (row["eum"], rand["eum"])
    assert row["hv"] > rand["hv"] + 2e5, (row["hv"], rand["hv"])


def test_resume_completes_run_without_duplicate_rows(tmp_path):
    out = str(tmp_path / "run")
    cfg = make_config("moma-td3", learning_starts=100, batch_size=32, hidden=(32, 32))
    common = dict(seed=1, out=out, eval_every_episodes=2, eval_weights=3, eval_episodes=1, task="Hopper-3x1",
                  max_episode_steps=50, checkpoint_every=60)
    first = Trainer(RunConfig(steps=300, **common), cfg, progress=False)
    first.train()
    rows_before = json.loads((tmp_path / "run" / "metrics.json").read_text())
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
