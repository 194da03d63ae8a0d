"""Defaults shared by the stack launcher and launch/stack.launch.py (one source for both).

action_timeout 0.0 and control_qos '' are the sim's "the mode's default": one control period and best effort in
realtime, a 0.5 s wait and reliable in lockstep (moma_ac.deploy.deadline, moma_common.graph.control_reliability)."""

SIM = {"task": "HalfCheetah-2x3", "seed": 0, "mode": "lockstep", "action_timeout": 0.0, "control_qos": "", "episodes": 0,
       "realtime_factor": 1.0, "max_episode_steps": 1000}
NAMESPACE = "/moma"
# No ROS_DOMAIN_ID / ROS_AUTOMATIC_DISCOVERY_RANGE here on purpose: the stack runs where ROS puts it (the
# environment, else ROS's defaults: domain 0, discovery SUBNET), so any shell, any moma tool and any
# standard ROS tool with the same environment reaches it (moma_common.graph.ros_environment says which).
