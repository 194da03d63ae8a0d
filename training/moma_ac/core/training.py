"""The training loop: collect with one omega per episode, update, evaluate, checkpoint, resume.

The trainer owns the loop; the algorithm never touches the env (skrl style).
"""
from __future__ import annotations

import contextlib
import csv
import dataclasses
import io
import json
import time
import warnings
from dataclasses import dataclass
from pathlib import Path
from typing import Callable

import numpy as np
import torch

from moma_ac.core import checkpoint, device as devices, metrics, testbed
from moma_ac.core.algos import check_algo, config_from_record, make_algo, make_config
from moma_ac.core.buffer import ReplayBuffer
from moma_ac.util.errors import MomaError, MomaWarning
from moma_ac.core.evaluation import EVAL_SEED, EnvPool, evaluate, evaluation_record
from moma_ac.util.io import aside_dirs, atomic_write_json, atomic_write_text, ensure_writable_dir, remove_temp_leftovers
from moma_ac.deploy.omega import sample_simplex
from moma_ac.util.run_lock import RunLock
from moma_ac.util.stop import GracefulStop
from moma_ac.core.tracking import tracker_for

METRIC_FIELDS = ("step", "episode", *metrics.NAMES, "wall_s")
PROGRESS_FILE = "progress.json"  # {step, steps, episode, wall_s, checkpoint_step} of a run in flight, every
# PROGRESS_EVERY_S and after each checkpoint (checkpoint_step: its last checkpoint's step, 0 before the first)
PROGRESS_EVERY_S = 5.0
RECORDS = ("metrics.csv", "metrics.json", PROGRESS_FILE)  # a run that has any is never started over silently


@dataclass(frozen=True, kw_only=True)
class RunConfig:
    """What one run trains on and how it is evaluated and saved (moma-train's flags; config.json's "run")."""

    task: str = "HalfCheetah-2x3"
    """task id (see moma_ac.core.testbed.TASKS)"""
    algo: str = "moma-td3"
    """algorithm: moma-td3, moma-ddpg, ind-td3 (IND MO-TD3 baseline) or outer-td3 (outer-loop MA-TD3 baseline)"""
    steps: int = 500_000
    """total environment steps"""
    seed: int = 0
    """seed of env resets, omega sampling, noise and network init"""
    out: str = "runs/default"
    """run directory (config, metrics.csv/json, checkpoint/)"""
    eval_every_episodes: int = 100
    """evaluate the coverage set every N training episodes (and at the end)"""
    eval_weights: int = 100
    """equally spaced omegas of the coverage set in each evaluation"""
    utility_weights: int = 50
    """equally spaced omegas of the paper's EUM (the policy conditioned on each; also EU_cs's omegas)"""
    eval_episodes: int = 5
    """deterministic episodes per omega"""
    checkpoint_every: int = 50_000
    """steps between checkpoints (taken at episode ends; also after every evaluation)"""
    threads: int = 0
    """torch intra-op threads (0 = torch default)"""
    max_episode_steps: int = 1000
    """episode cap (the paper's 1000)"""
    tensorboard: str = ""
    """TensorBoard event-file dir ('' = none): eval metrics and front, losses, mean Q, env steps/s"""
    wandb: bool = False
    """also log to a Weights & Biases run in --out (offline unless WANDB_MODE is set: no network needed)"""
    device: str = "auto"
    """cpu, cuda (or cuda:N) or auto (CUDA when torch sees it): networks, replay sampling and the update; acting
    runs there too, evaluation on a CPU copy of the actor (the computation a bundle does)"""

    def __post_init__(self):
        testbed.check_task_id(self.task)
        check_algo(self.algo)
        for name in ("steps", "eval_every_episodes", "eval_weights", "utility_weights", "eval_episodes", "checkpoint_every", "max_episode_steps"):
            if getattr(self, name) <= 0:
                raise MomaError(f"--{name.replace('_', '-')} must be > 0, got {getattr(self, name)}")
        if self.threads < 0:
            raise MomaError(f"--threads must be >= 0, got {self.threads}")
        devices.check(self.device)


def seed_everything(seed: int, device: torch.device | str = "cpu") -> tuple[np.random.Generator, torch.Generator]:
    """numpy's generator (env resets, omegas, buffer indices), the update's torch generator on `device`."""
    torch.manual_seed(seed)
    return np.random.default_rng(seed), torch.Generator(device=device).manual_seed(seed)


def actor_policy(actor):
    """Evaluation policy over the training actor, agent by agent through `forward_agent`: the same
    computation a bundle does, so a run's evaluation equals `moma-eval` of its exported bundle."""
    @torch.no_grad()
    def policy(obs: np.ndarray, w: np.ndarray) -> np.ndarray:
        w_t = torch.from_numpy(np.ascontiguousarray(w))
        out = np.zeros((obs.shape[0], actor.n_agents, actor.act_dim), dtype=np.float32)
        for i, a in enumerate(actor.act_dims):
            out[:, i, :a] = actor.forward_agent(torch.from_numpy(np.ascontiguousarray(obs[:, i])), w_t, i).numpy()
        return out
    return policy


def buffer_reward(reward: np.ndarray, fixed_omega: np.ndarray | None):
    """What the replay buffer stores of a step's vector reward: the vector, or omega . r for an outer-loop member."""
    return reward if fixed_omega is None else [fixed_omega @ reward]


def write_metrics(run_dir: Path, rows: list[dict]) -> None:
    buf = io.StringIO()
    writer = csv.DictWriter(buf, fieldnames=METRIC_FIELDS, extrasaction="ignore")
    writer.writeheader()
    writer.writerows(rows)
    atomic_write_text(run_dir / "metrics.csv", buf.getvalue())
    atomic_write_json(run_dir / "metrics.json", rows)


@contextlib.contextmanager
def evaluation_bar(show: bool, step: int):
    """A second progress bar while an evaluation runs (omegas done of the evaluation's, with its ETA), gone when
    it ends; yields evaluate()'s on_progress (None without a bar)."""
    if not show:
        yield None
        return
    from tqdm import tqdm

    bar = None

    def on_progress(done: float, total: int) -> None:
        nonlocal bar
        if bar is None:
            bar = tqdm(total=total, desc=f"evaluation at step {step}", unit="omega", leave=False, dynamic_ncols=True,
                       mininterval=1.0, bar_format="{desc}: {n:.0f}/{total} omegas |{bar}| {elapsed}<{remaining}")
        bar.n = min(done, total)
        bar.refresh() if done >= total else bar.update(0)
    try:
        yield on_progress
    finally:
        if bar is not None:
            bar.close()


class Trainer:
    """One training run: `Trainer(RunConfig(...), TD3Config(...)).train()` trains, evaluates every
    `eval_every_episodes`, checkpoints every `checkpoint_every` steps and writes the run directory
    (config.json, metrics.csv/json, checkpoint/); `resume=True` continues from its checkpoint."""

    def __init__(self, run: RunConfig, algo_config=None, resume: bool = False,
                 progress: bool = True, on_eval: Callable[[dict], None] | None = None,
                 fixed_omega: np.ndarray | None = None):
        """fixed_omega: train a scalar MA-TD3 on the reward omega.r (one member of the outer-loop
        baseline); the networks then see a constant preference input [1]."""
        self.run, self.progress, self.on_eval = run, progress, on_eval
        self.fixed_omega = None if fixed_omega is None else np.asarray(fixed_omega, dtype=np.float64)
        self.device = devices.resolve(run.device)  # before anything is written: a bad device leaves no run dir
        self.dir = ensure_writable_dir(run.out)
        self.ckpt_dir = self.dir / "checkpoint"
        # held from here to the end of train(): no other process writes this run meanwhile
        self.lock = RunLock(self.dir).acquire()
        try:
            self._setup(run, algo_config, resume)
        except BaseException:
            self.lock.release()
            raise

    def _setup(self, run: RunConfig, algo_config, resume: bool) -> None:
        if run.threads:
            torch.set_num_threads(run.threads)
        held = [p.name + ("/" if p.is_dir() else "") for p in (self.ckpt_dir, *aside_dirs(self.ckpt_dir),
                                                                *(self.dir / r for r in RECORDS)) if p.exists()]
        if held and not resume:
            raise MomaError(f"{run.out!r} already holds a run ({', '.join(held)}); pass --resume to continue it or "
                            "choose another --out")
        self.env = testbed.make(run.task, max_episode_steps=run.max_episode_steps)
        self.spec = self.env.spec
        self.algo_config = algo_config or make_config(run.algo)
        if self.algo_config.update_precision == "bfloat16" and not devices.native_bfloat16(self.device):
            warnings.warn(f"--update-precision bfloat16 on a {self.device.type} without bf16 hardware (no AMX-BF16 / "
                          "AVX512-BF16): torch emulates it, ~100x slower than float32 (bench/update.py)", stacklevel=2)
        self.rng, self.tgen = seed_everything(run.seed, self.device)
        learner_spec = self.spec if self.fixed_omega is None else dataclasses.replace(self.spec, objectives=("utility",))
        self.algo = make_algo(run.algo, learner_spec, self.algo_config, generator=self.tgen, device=self.device)
        s = learner_spec
        self.buffer = ReplayBuffer(min(self.algo_config.buffer_size, run.steps), s.n_agents, s.obs_dim, s.act_dim,
                                   s.n_objectives, device=self.device)
        self.pool = EnvPool(run.task, run.max_episode_steps)
        self.state = {"step": 0, "episode": 0, "rows": [], "last_ckpt_step": 0, "wall_s": 0.0}
        resumed = bool(resume and held) and self._resume()
        if not resumed:
            atomic_write_json(self.dir / "config.json", self.describe())
        # resumed: TensorBoard drops what was logged after the checkpoint (metrics.csv drops it too)
        self.tracker = tracker_for(run, learner_spec.objectives, self.describe(),
                                   purge_after=self.state["step"] if resumed else None)

    def describe(self) -> dict:
        return {"run": dataclasses.asdict(self.run), "device": str(self.device), "algo_config": self.algo_config.to_dict(),
                "task_spec": {"n_agents": self.spec.n_agents, "obs_dim": self.spec.obs_dim,
                              "act_dims": list(self.spec.act_dims), "objectives": list(self.spec.objectives)}}

    def _resume(self) -> bool:
        """Continue from the run's checkpoint, wherever a kill left it (checkpoint.recover); False when the run
        never wrote one and has nothing a fresh start would lose. A run with records (metrics, progress) but no
        usable checkpoint is refused, never started again from step 0."""
        try:
            saved = json.loads((self.dir / "config.json").read_text())
            saved["run"], saved["algo_config"]
        except (OSError, ValueError, KeyError, TypeError) as e:
            raise MomaError(f"--resume: {str(self.dir / 'config.json')!r} is unreadable "
                            f"({getattr(e, 'strerror', None) or e}): not a run this version can resume") from None
        mine = self.describe()
        defaults = {f.name: f.default for f in dataclasses.fields(RunConfig)}  # a field added since: its default
        # the evaluation protocol too: metrics rows of one run are comparable, config.json says how they were measured
        for key in ("task", "algo", "seed", "max_episode_steps", "eval_weights", "utility_weights", "eval_episodes"):
            if saved["run"].get(key, defaults[key]) != mine["run"][key]:
                raise MomaError(f"--resume: run was started with {key}={saved['run'].get(key, defaults[key])!r}, not "
                                f"{mine['run'][key]!r} (a resumed run keeps its settings)")
        # the algorithm's settings too (a field added since the run started counts at its default)
        started = config_from_record(saved["run"]["algo"], saved["algo_config"]).to_dict()
        changed = [k for k, v in mine["algo_config"].items() if started[k] != v]
        if changed:
            raise MomaError("--resume: run was started with " + ", ".join(
                f"{k}={started[k]!r}, not {mine['algo_config'][k]!r}" for k in changed) + " (a resumed run keeps its settings)")
        state = checkpoint.recover(self.dir, self.algo, self.buffer, self.tgen)
        if state is None:
            return self._no_checkpoint()
        remove_temp_leftovers(self.dir)  # half-written files of a run that was killed mid-write
        self.state = state
        try:
            self.rng.bit_generator.state = self.state.pop("np_rng")
        except (TypeError, ValueError, KeyError) as e:
            raise checkpoint.Damaged(f"checkpoint {str(self.ckpt_dir)!r}: its generator state is unusable: {e}") from None
        self.state.pop("optimizers", None)
        self.algo.n_updates = self.state.pop("n_updates")
        write_metrics(self.dir, self.state["rows"])  # drop any row written after the checkpoint
        return True

    def _no_checkpoint(self) -> bool:
        """--resume of a run without a usable checkpoint: refused when it had one (an evaluation's metrics row, each
        followed by a checkpoint, or progress.json's checkpoint_step says so), nothing changed; a run stopped before
        its first checkpoint (progress.json only, checkpoint_step 0 or, from the version before, absent) has nothing
        to resume and starts over, with one MomaWarning. Returns False (start)."""
        reasons = [r for r in RECORDS[:2] if (self.dir / r).exists()]
        progress, at = None, 0
        try:
            progress = json.loads((self.dir / PROGRESS_FILE).read_text())
            at, had = int(progress["step"]), int(progress.get("checkpoint_step", 0))
            if had:
                reasons.append(f"progress.json: a checkpoint at step {had}")
        except FileNotFoundError:
            pass
        except (OSError, ValueError, KeyError, TypeError, AttributeError):
            reasons.append("progress.json unreadable")  # it may have had one
        if reasons:
            raise MomaError(f"--resume: {self.run.out!r} holds a run that had a checkpoint ({', '.join(reasons)}"
                            f"{f'; stopped at step {at}' if at else ''}) but no checkpoint to resume from; nothing "
                            "was changed. Unpack its capsule (moma-capsule unpack) if it has one, or remove the "
                            "directory to start it over")
        if progress is not None:
            warnings.warn(f"{self.run.out!r} stopped at step {at} before its first checkpoint: nothing to resume, "
                          "starting it over", MomaWarning, stacklevel=3)
        return False

    def save_checkpoint(self) -> None:
        st = {**self.state, "np_rng": self.rng.bit_generator.state, "n_updates": self.algo.n_updates,
              "last_ckpt_step": self.state["step"]}
        checkpoint.save(self.ckpt_dir, self.algo, self.buffer, st, self.tgen)
        self.state["last_ckpt_step"] = self.state["step"]
        self.write_progress()  # says a checkpoint exists: a resume that then finds none refuses

    def write_progress(self) -> None:
        """progress.json, read by moma-sweep's step bar (runs in Ray workers show no bar of their own) and --resume."""
        st = self.state
        atomic_write_json(self.dir / PROGRESS_FILE, {"step": st["step"], "steps": self.run.steps, "episode": st["episode"],
                                                     "wall_s": round(st["wall_s"], 1),
                                                     "checkpoint_step": st["last_ckpt_step"]})

    def policy(self):
        policy = actor_policy(devices.on_cpu(self.algo.actor))
        if self.fixed_omega is None:
            return policy
        return lambda obs, w: policy(obs, np.ones((obs.shape[0], 1), dtype=np.float32))

    def evaluate(self) -> dict:
        member = self.fixed_omega is not None  # a fixed-omega outer-loop member: one point, no EUM set
        with evaluation_bar(self.progress, self.state["step"]) as on_progress:
            cs = evaluate(self.policy(), self.run.task, 1 if member else self.run.eval_weights, self.run.eval_episodes,
                          seed=EVAL_SEED, pool=self.pool, max_episode_steps=self.run.max_episode_steps,
                          n_objectives=self.spec.n_objectives, n_utility_weights=0 if member else self.run.utility_weights,
                          on_progress=on_progress)
        row = {"step": self.state["step"], "episode": self.state["episode"], **cs.metrics(),
               "wall_s": round(self.state["wall_s"], 1), **evaluation_record(cs)}
        self.state["rows"].append(row)
        write_metrics(self.dir, self.state["rows"])
        if self.tracker:
            self.tracker.evaluation(row)
        if self.on_eval:
            self.on_eval(row)
        return row

    def run_episode(self) -> np.ndarray:
        """One training episode with one omega. Returns its undiscounted vector return."""
        cfg, st = self.algo_config, self.state
        if self.fixed_omega is None:
            w = sample_simplex(self.rng, self.spec.n_objectives, alpha=self.algo_config.preference_alpha,
                               uniform=self.algo_config.preference_uniform)
        else:
            w = np.ones(1, dtype=np.float32)
        w_t = torch.from_numpy(w).unsqueeze(0).to(self.device)
        reset_seed = int(self.rng.integers(2**31))
        # kept so a compact resume capsule can rebuild the replay buffer by replaying the stored actions
        st.setdefault("reset_seeds", []).append(reset_seed)
        obs = self.env.reset_arrays(seed=reset_seed).astype(np.float32)
        ret = np.zeros(self.spec.n_objectives)
        mask = self.algo.action_mask.numpy()
        while True:
            if st["step"] < cfg.learning_starts:
                action = self.rng.uniform(-1, 1, mask.shape).astype(np.float32) * mask
            else:
                obs_t = torch.from_numpy(obs).unsqueeze(0).to(self.device)
                action = self.algo.act(obs_t, w_t, cfg.exploration_noise)[0].cpu().numpy()
            next_obs, reward, term, trunc = self.env.step_arrays(action)
            next_obs = next_obs.astype(np.float32)
            self.buffer.add(obs, action, buffer_reward(reward, self.fixed_omega), next_obs, term, w)
            ret += reward
            obs = next_obs
            st["step"] += 1
            if st["step"] >= cfg.learning_starts and self.buffer.size >= cfg.batch_size:
                stats = self.algo.update(self.buffer.sample(cfg.batch_size, self.rng))
                if self.tracker:
                    self.tracker.update(st["step"], stats)
            if term or trunc or st["step"] >= self.run.steps:
                break
        st["episode"] += 1
        return ret

    def train(self) -> dict | None:
        from tqdm import tqdm

        st, run = self.state, self.run
        self.lock.acquire()  # again, for a second train() of this Trainer
        bar = tqdm(total=run.steps, initial=st["step"], disable=not self.progress, unit="step",
                   dynamic_ncols=True, mininterval=1.0)
        t0, wall0, last_step = time.perf_counter(), st["wall_s"], st["step"]
        last_progress = -PROGRESS_EVERY_S
        # SIGINT / SIGTERM: the episode ends (and its evaluation, if due), the checkpoint is written, then
        # Interrupted (exit 130 / 143); a second signal stops at once (the last checkpoint stays)
        stop = GracefulStop("finishing this episode, then writing the checkpoint (send it again to stop at once)")
        try:
            with stop:
                while st["step"] < run.steps:
                    ret = self.run_episode()
                    st["wall_s"] = wall0 + time.perf_counter() - t0
                    bar.update(st["step"] - last_step)
                    last_step = st["step"]
                    post = {"ret": np.array2string(ret, precision=0, separator=","),
                            "sps": f"{st['step'] / max(st['wall_s'], 1e-9):.0f}"}
                    if st["rows"]:
                        post.update(eum=f"{st['rows'][-1]['eum']:.0f}", hv=f"{st['rows'][-1]['hv']:.3g}")
                    bar.set_postfix(post, refresh=False)
                    if self.tracker:
                        self.tracker.speed(st["step"], st["step"] / max(st["wall_s"], 1e-9))
                    done = st["step"] >= run.steps
                    if done or time.perf_counter() - last_progress >= PROGRESS_EVERY_S:
                        self.write_progress()
                        last_progress = time.perf_counter()
                    if st["episode"] % run.eval_every_episodes == 0 or done:
                        row = self.evaluate()
                        # the bar's last line shows this evaluation (before: the previous one's, at the end too)
                        bar.set_postfix({**post, "eum": f"{row['eum']:.0f}", "hv": f"{row['hv']:.3g}"}, refresh=True)
                        self.save_checkpoint()
                    elif st["step"] - st["last_ckpt_step"] >= run.checkpoint_every:
                        self.save_checkpoint()
                    if stop.requested and not done:
                        if st["last_ckpt_step"] != st["step"]:
                            self.save_checkpoint()
                        raise stop.interrupted(f"at step {st['step']} of {run.steps}: checkpoint written "
                                               f"({str(self.ckpt_dir)!r}); --resume continues the run")
        finally:
            bar.close()
            if self.tracker:
                self.tracker.close()
            self.lock.release()
        return st["rows"][-1] if st["rows"] else None
