# One finished episode of the sim (latched, depth 100): a plottable record for Foxglove / PlotJuggler.
std_msgs/Header header      # stamp: sim time at the episode's end
string task
string mode                 # lockstep | realtime
uint32 episode
uint32 seed                 # the reset seed of this episode
uint32 steps
bool terminated             # false: truncated (time limit) or ended by the reset service (see reason)
string reason               # "" or why it ended early (e.g. "reset service")
string[] objectives         # names of the objectives, in the order of returns
float64[] returns           # undiscounted return of each objective
float32[] preference        # the omega the agents acted with (the owner's when they disagreed)
uint32[] deadline_misses    # per agent: steps run with zero torque for a missing answer
