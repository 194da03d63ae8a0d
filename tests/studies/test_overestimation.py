import numpy as np
import pytest
import torch
from scipy import stats

from moma_ac.core.networks import MultiHeadActor, VectorCritics
from moma_ac.studies.overestimation import discounted_from, scalarised_estimate, study, summarise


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


def test_summary_reports_both_one_sided_tests_and_the_papers_direction_per_algorithm():
    e = [1.0, 2.0, 0.5, 3.0, -0.5]
    s = summarise(e)
    assert s["mean"] == pytest.approx(1.2) and s["std"] == pytest.approx(np.std(e, ddof=1))
    assert s["p_greater"] == pytest.approx(stats.ttest_1samp(e, 0, alternative="greater").pvalue)
    assert s["p_less"] == pytest.approx(stats.ttest_1samp(e, 0, alternative="less").pvalue)
    assert s["p_greater"] < 0.5 < s["p_less"]  # a positive mean: evidence for optimism, none for conservatism
    td3, ddpg = summarise(e, "moma-td3"), summarise(e, "moma-ddpg")
    assert (td3["paper_alternative"], td3["p_paper"]) == ("less", s["p_less"])  # MOMA-TD3: conservative
    assert (ddpg["paper_alternative"], ddpg["p_paper"]) == ("greater", s["p_greater"])  # MOMA-DDPG: optimistic
    assert "p_paper" not in summarise(e, "ind-td3")


def test_study_with_constant_critic_on_a_real_env():
    """Known critic (100 per objective, so w.Q = 100 for any omega): error = 100 - realised return."""
    torch.manual_seed(0)
    actor = MultiHeadActor(9, (1, 1, 1), 2, (8,))
    critics = VectorCritics(3 * (9 + 1) + 2, 2, 2, (4,))
    with torch.no_grad():
        for layer in (*critics.layers, critics.out):
            layer.weight.zero_()
            layer.bias.zero_()
        critics.out.bias += 100.0
    out = study(actor, critics, "Hopper-3x1", n_samples=4, gamma=0.9, max_episode_steps=30)
    assert out["n"] == 4 and np.allclose(out["estimates"], 100.0, atol=1e-4)
    np.testing.assert_allclose(out["errors"], np.array(out["estimates"]) - np.array(out["realised"]))
    # Hopper's per-step utilities are O(1), so a 30-step discounted tail is far below 100: overestimation
    assert all(abs(r) < 50 for r in out["realised"]) and out["p_greater"] < 0.01 < 0.99 < out["p_less"]
