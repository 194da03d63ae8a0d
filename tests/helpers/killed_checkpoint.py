"""A training run SIGKILLed at one step of writing one of its checkpoints (tests/core/test_checkpoint.py).

    python tests/helpers/killed_checkpoint.py OUT POINT N

trains RUN (below) into OUT and kills itself at fault point POINT (moma_ac.core.checkpoint.fault_point's names:
"model.safetensors:half", "model.safetensors", "buffer.npz", "state.json", then replace_dir's "final->old",
"tmp->final", "old removed") of its N-th checkpoint: the files are left exactly as a kill there leaves them."""
import os
import signal
import sys

import torch

from moma_ac.core import checkpoint
from moma_ac.core.algos import make_config
from moma_ac.core.training import RunConfig, Trainer

CFG = dict(learning_starts=100, batch_size=32, hidden=(32, 32))
RUN = dict(seed=3, steps=400, eval_every_episodes=4, eval_weights=3, utility_weights=3, eval_episodes=1,
           task="Hopper-3x1", max_episode_steps=60, checkpoint_every=100, threads=1)


def main(out: str, point: str, n: int) -> None:
    torch.set_num_threads(1)
    writes, real_write = [], checkpoint.write

    def counted(*args, **kw):
        writes.append(1)
        return real_write(*args, **kw)

    def fault(name: str) -> None:
        if name == point and len(writes) == n:
            os.kill(os.getpid(), signal.SIGKILL)
    checkpoint.write, checkpoint.fault_point = counted, fault
    Trainer(RunConfig(out=out, **RUN), make_config("moma-td3", **CFG), progress=False).train()
    sys.exit(f"never reached {point} of checkpoint {n}")


if __name__ == "__main__":
    main(sys.argv[1], sys.argv[2], int(sys.argv[3]))
