"""Experiment tracking beside metrics.csv: TensorBoard event files (`moma-train --tensorboard DIR`) and,
optionally, a Weights & Biases run (`--wandb`: offline unless WANDB_MODE says otherwise, so nothing needs a
network; `wandb sync` uploads it later).

What a run logs, at the env step it happened:
- `eval/<metric>` for every evaluation: the numbers metrics.csv holds (metrics.NAMES), and `eval/front`,
  the front as a figure;
- `train/<loss>` and `train/q_mean/<objective>` (Q1's mean over the batch), averaged over every
  `update_log_every` updates (per agent for ind-td3: `train/agent<i>/...`);
- `train/env_steps_per_s` at every episode end.
"""
from __future__ import annotations

import os
from pathlib import Path

import torch

from moma_ac.core import metrics
from moma_ac.util.errors import MomaError
from moma_ac.util.plotting import front_figure

UPDATE_LOG_EVERY = 1000  # updates averaged into one train/ point (1 per 1000 env steps)


class Tracker:
    def __init__(self, objectives, *, tensorboard: str = "", wandb_dir: str = "", config: dict | None = None,
                 name: str = "", purge_after: int | None = None, update_log_every: int | None = None):
        """tensorboard: event-file dir ('' = none); wandb_dir: where the W&B run lives ('' = no W&B);
        purge_after: a resumed run's checkpoint step (TensorBoard drops what an earlier process logged after
        it, as the run's metrics.csv does)."""
        self.objectives, self.every = list(objectives), update_log_every or UPDATE_LOG_EVERY
        self.sums, self.counts = {}, {}
        self.tb = self.wandb = None
        if tensorboard:
            from torch.utils.tensorboard import SummaryWriter
            self.tb = SummaryWriter(tensorboard, purge_step=None if purge_after is None else purge_after + 1)
        if wandb_dir:
            try:
                import wandb
            except ImportError as e:
                raise MomaError("--wandb needs the wandb package (pip install wandb)") from e
            os.environ.setdefault("WANDB_MODE", "offline")  # nothing may need a network
            os.environ.setdefault("WANDB_SILENT", "true")
            self.wandb = wandb.init(dir=wandb_dir, name=name or None, config=config or {}, reinit="create_new")
            self.wandb.define_metric("*", step_metric="env_step")

    @property
    def active(self) -> bool:
        return self.tb is not None or self.wandb is not None

    def _scalars(self, step: int, values: dict[str, float]) -> None:
        if self.tb is not None:
            for k, v in values.items():
                self.tb.add_scalar(k, v, step)
        if self.wandb is not None:
            self.wandb.log({"env_step": step, **values})

    def update(self, step: int, stats: dict) -> None:
        """One update's output (floats, or [d] tensors for per-objective values): summed on their device,
        written as means every `update_log_every` updates."""
        for k, v in stats.items():
            self.sums[k] = self.sums.get(k, 0) + (v.detach() if torch.is_tensor(v) else v)
            self.counts[k] = self.counts.get(k, 0) + 1
        if max(self.counts.values()) < self.every:
            return
        out = {}
        for k, total in self.sums.items():
            mean = torch.as_tensor(total, dtype=torch.float64).cpu() / self.counts[k]
            if mean.ndim == 0:
                out[f"train/{k}"] = float(mean)
            else:  # one value per objective
                out.update({f"train/{k}/{o}": float(x) for o, x in zip(self.objectives, mean)})
        self.sums, self.counts = {}, {}
        self._scalars(step, out)

    def speed(self, step: int, steps_per_s: float) -> None:
        self._scalars(step, {"train/env_steps_per_s": steps_per_s})

    def evaluation(self, row: dict) -> None:
        """An evaluation row as metrics.csv stores it (step, metrics.NAMES, front, returns)."""
        step = int(row["step"])
        self._scalars(step, {f"eval/{k}": float(row[k]) for k in metrics.NAMES})
        if len(self.objectives) >= 2 and row.get("front"):
            fig = front_figure(row["returns"], row["front"], self.objectives, title=f"step {step}",
                               hv_ref=metrics.HV_REFERENCE)
            if self.wandb is not None:
                import wandb
                self.wandb.log({"env_step": step, "eval/front": wandb.Image(fig)})
            if self.tb is not None:
                self.tb.add_figure("eval/front", fig, step, close=True)
            else:
                from moma_ac.util.plotting import pyplot
                pyplot().close(fig)
        self.flush()

    def flush(self) -> None:
        if self.tb is not None:
            self.tb.flush()

    def close(self) -> None:
        if self.tb is not None:
            self.tb.close()
        if self.wandb is not None:
            self.wandb.finish()
        self.tb = self.wandb = None


def tracker_for(run, objectives, config: dict, purge_after: int | None = None) -> Tracker | None:
    """The run's Tracker from its RunConfig (`tensorboard`, `wandb`), or None when it logs to neither."""
    if not run.tensorboard and not run.wandb:
        return None
    if run.tensorboard:
        Path(run.tensorboard).mkdir(parents=True, exist_ok=True)
    return Tracker(objectives, tensorboard=run.tensorboard, wandb_dir=run.out if run.wandb else "", config=config,
                   name=f"{run.task}/{run.algo}/seed_{run.seed}", purge_after=purge_after)
