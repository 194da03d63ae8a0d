"""Bring your own env (issue 41): the testbed env passes MOMAland's own API test, and moma-train trains
MOMA-TD3 on a MOMAland continuous env named by entry point (CrazyRL's catch_v0), whose bundle then runs."""
import json
import warnings

import numpy as np
import pytest

import moma_ac
from conftest import run_cli
from processes import assert_one_line_error


def test_momalands_api_test_passes_on_the_testbed_env(capsys):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        from momaland.test.api_test import api_test
        from momaland.utils.conversions import mo_parallel_to_aec
    api_test(mo_parallel_to_aec(moma_ac.make_env("HalfCheetah-2x3", max_episode_steps=50)), num_cycles=100)
    assert "Passed API test" in capsys.readouterr().out


def test_moma_train_runs_moma_td3_on_a_momaland_env_and_its_bundle_runs(tmp_path):
    run, out = tmp_path / "run", tmp_path / "bundle"
    r = run_cli("moma-train", "--task", "momaland:catch_v0", "--steps", "1500", "--out", run, "--seed", "0",
                "--max-episode-steps", "100", "--coverage-omegas", "5", "--eum-omegas", "5", "--eval-episodes", "1",
                "--checkpoint-every", "1500", "--no-progress")
    assert r.returncode == 0, r.stderr
    rows = json.loads((run / "metrics.json").read_text())
    assert rows[-1]["step"] == 1500 and np.isfinite(rows[-1]["eum"]) and len(rows[-1]["front"]) >= 1
    assert run_cli("moma-export", run, "--out", out).returncode == 0
    team = moma_ac.load_team(out)
    assert len(team) == 4  # CrazyRL catch: four drones, one decentralised policy each
    env = moma_ac.make_env("momaland:catch_v0", max_episode_steps=20)
    obs = env.reset_arrays(seed=1)
    for _ in range(20):
        actions = np.stack([agent(obs[i, : agent.spec.obs_dim], [0.5, 0.5]) for i, agent in enumerate(team)])
        obs, reward, terminated, truncated = env.step_arrays(actions)
        assert reward.shape == (2,) and np.isfinite(reward).all()
        if terminated or truncated:
            break


@pytest.mark.parametrize("task, text", [
    ("nosuch.module:factory", "cannot import it"),
    ("momaland:nope", "unknown MOMAland env 'nope'"),
    ("momaland:moconnect4_v0", "has no parallel version"),
    ("momaland:mobeach_v0", "MOMA-AC needs a 1-d Box"),
])
def test_an_env_moma_ac_cannot_train_is_refused_in_one_line(tmp_path, task, text):
    assert_one_line_error(run_cli("moma-train", "--task", task, "--steps", "10", "--out", tmp_path / "r"), text)
