"""The paper's published numbers and claims, for reports that put our runs next to them.

Rows: mean (std) over the paper's 10 seeds at 500k steps (its HalfCheetah-2x3 table); the paper reports EUM,
HV, cardinality and sparsity (no EU_cs or consistency)."""
from __future__ import annotations

PAPER_SEEDS = 10
PAPER_ROWS = {
    "HalfCheetah-2x3": {
        "moma-td3": {"eum": (1966.52, 260.62), "hv": (3.45e6, 2.12e5), "cardinality": (20.5, 6.43),
                     "sparsity": (3.05e5, 1.81e5)},
        "ind-td3": {"eum": (1095.29, 385.89), "hv": (2.44e6, 3.68e5), "cardinality": (20.6, 9.88),
                    "sparsity": (1.53e5, 1.54e5)},
        "moma-ddpg": {"eum": (724.09, 778.32), "hv": (1.74e6, 9.61e5), "cardinality": (13.6, 7.29),
                      "sparsity": (5.95e4, 6.93e4)},
        "outer-td3": {"eum": (886.52, 283.46), "hv": (2.11e6, 2.9e5), "cardinality": (2.8, 0.42),
                      "sparsity": (3.19e6, 3.01e6)},
    },
}
METHOD_NAMES = {"moma-td3": "MOMA-TD3", "ind-td3": "IND MO-TD3", "moma-ddpg": "MOMA-DDPG",
                "outer-td3": "Outer-loop MA-TD3"}

# "MOMA-TD3 beats X on metric": the paper's comparison claims, tested with two-sided Welch over seeds
COMPARISON_CLAIMS = [("moma-td3", other, metric) for metric in ("eum", "hv")
                     for other in ("ind-td3", "outer-td3", "moma-ddpg")]
# the paper's utility-error claims (the direction of each centralised critic's error) live with the study
# that measures them: moma_ac.studies.overestimation.PAPER_HYPOTHESIS
