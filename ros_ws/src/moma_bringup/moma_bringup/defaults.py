"""Defaults shared by the stack launcher and launch/stack.launch.py (one source for both)."""

SIM = {"task": "HalfCheetah-2x3", "seed": 0, "mode": "lockstep", "action_timeout": 0.5, "episodes": 0,
       "realtime_factor": 1.0, "max_episode_steps": 1000}
NAMESPACE = "/moma"
DOMAIN_ID = 42
DISCOVERY_RANGE = "LOCALHOST"  # only processes on this host see the graph unless opened explicitly
