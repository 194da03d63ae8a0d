"""scripts/critic_per_omega.py: the critic's value of each omega's policy against what a reference policy
realises, read from a run's checkpoint."""
import subprocess

from conftest import BIN, REPO
from moma_ac.core.algos import make_config
from moma_ac.core.training import RunConfig, Trainer

SCRIPT = [str(BIN / "python"), str(REPO / "scripts" / "critic_per_omega.py")]


def test_critic_per_omega_scores_each_omega_on_the_reference_policys_states(tmp_path):
    run = tmp_path / "run"
    Trainer(RunConfig(steps=120, seed=0, out=str(run), task="Walker2d-2x3", max_episode_steps=40, checkpoint_every=100,
                      eval_every_episodes=1000), make_config("moma-td3", learning_starts=50, batch_size=16, hidden=(16,)),
            progress=False).train()
    r = subprocess.run([*SCRIPT, str(run), "--omegas", "3", "--max-steps", "12"], capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr
    assert "at 120 steps, gamma 0.99; reference omega_0 0.5" in r.stdout, r.stdout
    rows = [line.split() for line in r.stdout.splitlines()[2:]]
    assert [row[0] for row in rows] == ["1.00", "0.50", "0.00"], r.stdout
    assert all(1 <= int(row[1]) <= 12 for row in rows)
    realised = [float(row[3]) for row in rows]  # w.G is linear in w: the middle is the mean of the ends
    assert abs(realised[1] - (realised[0] + realised[2]) / 2) < 0.11, realised
    assert len({float(row[2]) for row in rows}) == 3  # the critic's value differs with omega
    bad = subprocess.run([*SCRIPT, str(tmp_path / "missing")], capture_output=True, text=True, timeout=60)
    assert bad.returncode == 2 and "critic_per_omega: error:" in bad.stderr and "Traceback" not in bad.stderr
