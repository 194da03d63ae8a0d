# A vector reward (or any per-objective value) with its labels: moma_sim publishes one per step on `reward`.
std_msgs/Header header  # stamp: the sim time of the step the reward belongs to
string[] objectives     # names, in the order of values
float64[] values
