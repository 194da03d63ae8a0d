# One agent's answer to one AgentObservation: policy node -> moma_sim.
std_msgs/Header header  # stamp: the stamp of the observation it answers; frame_id: ""
string sim_run          # the sim_run of that observation
float32[] preference    # the normalised omega the actor was conditioned on for this answer
string[] name           # the agent's actuated joints, in the bundle's order
float64[] control       # normalised actuator control in [-1, 1] (MuJoCo ctrl), not a torque: the joint
                        # torque is gear x control in N.m, gear from the task's MuJoCo model (actuator_gear)
