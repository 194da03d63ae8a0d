"""The paper: the MaMuJoCo testbed, networks, replay buffer, MOMA-TD3/DDPG (algos/), the training loop,
checkpoints, evaluation and metrics. Imports deploy and util, never studies or cli."""
