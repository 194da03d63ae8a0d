"""MOMA-AC: preference-conditioned multi-objective multi-agent actor-critic (MOMA-TD3, MOMA-DDPG).

Pure Python/torch: nothing in this package imports ROS.
"""

__version__ = "0.1.0"
