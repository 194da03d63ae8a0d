import numpy as np
import pytest
import torch
from scipy import stats

from moma_ac.networks import MultiHeadActor, VectorCritics
from moma_ac.overestimation import discounted_from, scalarised_estimate, study, summarise


def test_discounted_tail_by_hand():
    assert discounted_from([1.0, 2.0, 3.0, 4.0], 1, 0.5) == pytest.approx(2 + 0.5 * 3 + 0.25 * 4)


def test_estimate_takes_min_over_twins_of_scalarised_value():
    critics = VectorCritics(in_dim=2 * (3 + 1) + 2, n_objectives=2, n_critics=2, hidden=(4,))
    with torch.no_grad():
        for layer in (*critics.layers, critics.out):
            layer.weight.zero_()
        critics.out.bias[0, 0] = torch.tensor([10.0, 0.0])
        critics.out.bias[1, 0] = torch.tensor([2.0, 6.0])
    w = np.array([0.5, 0.5])
    assert scalarised_estimate(critics, np.zeros((2, 3)), np.zeros((2, 1)), w) == pytest.approx(4.0)  # min(5, 4)


def test_summary_is_one_sided_t_test():
    e = [1.0, 2.0, 0.5, 3.0, -0.5]
    s = summarise(e)
    assert s["mean"] == pytest.approx(1.2) and s["std"] == pytest.approx(np.std(e, ddof=1))
    assert s["p_value"] == pytest.approx(stats.ttest_1samp(e, 0, alternative="greater").pvalue)


def test_study_with_constant_critic_on_a_real_env():
    """Known critic (constant 100 per objective) and known return: the error equals 100 - realised."""
    actor = MultiHeadActor(9, (1, 1, 1), 2, (8,))
    critics = VectorCritics(3 * (9 + 1) + 2, 2, 2, (4,))
    with torch.no_grad():
        for layer in (*critics.layers, critics.out):
            layer.weight.zero_()
            layer.bias.zero_()
        critics.out.bias += 100.0
    out = study(actor, critics, "Hopper-3x1", n_samples=4, gamma=0.0, max_episode_steps=30)
    # gamma 0: realised = w.r_t of one step; Hopper rewards per step are small, so every error is near 100
    assert out["n"] == 4 and all(90 < e < 100.5 for e in out["errors"]) and out["p_value"] < 0.01
