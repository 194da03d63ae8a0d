# One agent's local observation at one control step: moma_sim -> that agent's policy node.
# The joints it observes (its own, its neighbours', the root; MaMuJoCo's local view), with the field
# names of sensor_msgs/JointState. NaN where MaMuJoCo does not observe a field.
std_msgs/Header header  # stamp: the sim time of this step (what the sim publishes on /clock); frame_id: ""
string sim_run          # this sim process's run id: a restarted sim's stamps start again at 0
string[] name
float64[] position      # MuJoCo qpos of each joint: rad (hinge) or m (slide)
float64[] velocity      # MuJoCo qvel: rad/s or m/s
