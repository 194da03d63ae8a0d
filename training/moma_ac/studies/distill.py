"""GPI distillation: teach a trained actor, at every omega, the best behaviour its own coverage set offers there.

Why: a preference-conditioned actor can hold, at omega_a, a gait that omega_b would score far above what omega_b's
own conditioning delivers (Walker2d's bundle: 96% of the EUM omegas get less than the best front point for
themselves). Generalised policy improvement (Barreto et al. 2017) says acting as the best known policy for w is
at least as good as any of them; distillation puts that choice back into the one network, so each agent still
maps (o_i, w) -> a_i alone, decentralised, with nothing added to deployment.

1. Candidates: the teacher conditioned on C omegas of the selection protocol (evaluation.SELECT: C equal cells' quarter
   points, no report or held-out omega), its mean vector return V_c from the selection protocol's start
   states (CANDIDATE_SEED = evaluation.SELECT_SEED, never the report's EVAL_SEED): no choice sees a reported start
   or omega (tests/studies/test_distill.py pins it).
2. Target omega of any w (TargetMap): the teacher's own behaviour at w is estimated by the nearest candidate's
   V. Within `tolerance` * |best utility| + `tolerance_abs` of the best candidate under w (numpy.isclose's rtol and
   atol) it is kept (target w itself);
   otherwise w is taught the acceptable candidate whose V is nearest the one it had (the smallest change that
   makes w's utility acceptable, so the front keeps as many distinct behaviours as the tolerance allows).
3. DAgger (Ross et al. 2011): omegas drawn on the simplex, episodes played by the teacher at the target omegas
   (round 0) then by the student, every visited (o, w) labelled with teacher(o, target(w)); the student, a copy
   of the teacher, regresses on the aggregated set (MSE on the actions). With `play_noise` every round plays
   with Gaussian action noise (DART, Laskey et al. 2017), the labels stay noiseless.

Several teachers (other runs of the same task): GPI over the union of their policies. Every teacher's candidates
compete in step 2; a target is then (teacher, omega), and the label teacher_k(o, target omega). "Own behaviour"
stays the first teacher's, the one the student is copied from (Walker2d: one run walks fast at the speed end,
another stands at the energy end; neither alone has both).
"""
from __future__ import annotations

import copy
from dataclasses import asdict, dataclass

import numpy as np
import torch

from moma_ac.util.errors import MomaError
from moma_ac.core.evaluation import HELDOUT_SEED, SELECT, SELECT_SEED, evaluate, EnvPool, run_episodes, selection_omegas
from moma_ac.core.networks import MultiHeadActor, load_linears
from moma_ac.deploy.omega import sample_simplex

CANDIDATE_SEED = SELECT_SEED  # candidate episode e starts from reset(CANDIDATE_SEED + e): the selection protocol's
ROLLOUT_SEED = 30_000  # DAgger episode k of round r starts from reset(ROLLOUT_SEED + r * 1000 + k)


@dataclass
class DistillConfig:
    tolerance: float = 0.02
    """an omega keeps its own behaviour when its utility is within this share of |best candidate utility| (plus
    tolerance_abs)"""
    tolerance_abs: float = 0.0
    """utility units also allowed: a share of |best| is ~0 where utilities are ~0 (HalfCheetah's slow, efficient
    gaits at omega_forward 0.1-0.2, off the convex hull, are the front's hypervolume at almost no utility)"""
    candidates: int = 100
    """selection-protocol omegas the teacher is evaluated at (the candidate behaviours: quarter points of equal cells)"""
    candidate_episodes: int = 5
    """episodes per candidate omega"""
    iterations: int = 4
    """DAgger rounds (round 0 plays the teacher at the target omegas, later rounds the student)"""
    episodes: int = 32
    """episodes per round, each at an omega drawn on the simplex"""
    omega_relabel: int = 0
    """extra omegas drawn per visited state, each labelled with teacher(o, its target): teaches the map over the
    whole simplex, not only at the episodes' omegas (0: the episode's omega only)"""
    vertex_share: float = 0.1
    """share of a round's omegas drawn at the simplex's vertices (single-objective omegas; a Dirichlet misses them)"""
    epochs: int = 4
    """passes over the aggregated data after each round"""
    play_noise: float = 0.0
    """std of Gaussian noise on the played actions, every round (DART, Laskey et al. 2017): the data then covers
    the states a small imitation error drifts into, labelled with how the teacher recovers from them (Walker2d's
    student, at MSE ~0.008, still falls where its teacher walks). 0: noiseless play"""
    batch_size: int = 256
    learning_rate: float = 1e-4
    max_episode_steps: int = 1000
    seed: int = 0

    def check(self) -> None:
        if not 0 <= self.tolerance < 1:
            raise MomaError(f"tolerance is a share in [0, 1), got {self.tolerance}")
        if not self.tolerance_abs >= 0:
            raise MomaError(f"tolerance_abs is utility units >= 0, got {self.tolerance_abs}")
        if self.omega_relabel < 0:
            raise MomaError(f"omega_relabel must be >= 0, got {self.omega_relabel}")
        for name in ("candidates", "candidate_episodes", "iterations", "episodes", "epochs", "batch_size",
                     "max_episode_steps"):
            if getattr(self, name) < 1:
                raise MomaError(f"{name} must be >= 1, got {getattr(self, name)}")
        if self.episodes > 1000 or ROLLOUT_SEED + self.iterations * 1000 > HELDOUT_SEED:
            raise MomaError("episodes <= 1000 and iterations <= 20: the DAgger starts (ROLLOUT_SEED + round * 1000 + k) "
                            "stay off the held-out protocol's")
        if not self.play_noise >= 0:
            raise MomaError(f"play_noise is an action std >= 0, got {self.play_noise}")
        if not 0 <= self.vertex_share <= 1 or not self.learning_rate > 0:
            raise MomaError("vertex_share is a share in [0, 1] and learning_rate must be > 0")


@dataclass
class TargetMap:
    """Which omega's behaviour each w is taught: w itself, or an acceptable candidate's (module docstring, 2)."""

    weights: np.ndarray  # [C, d] candidate omegas
    values: np.ndarray  # [C, d] the teacher's mean return at each
    tolerance: float
    sources: np.ndarray | None = None  # [C] which teacher each candidate is (None: all the first)
    tolerance_abs: float = 0.0

    def __post_init__(self):
        if self.sources is None:
            self.sources = np.zeros(len(self.weights), dtype=np.int64)

    def __call__(self, w: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """w [B, d] -> (target omegas [B, d] float32, their teacher [B] int, kept [B] bool: the first teacher at
        w itself)."""
        w = np.atleast_2d(np.asarray(w, dtype=np.float64))
        utility = w @ self.values.T  # [B, C]
        best = utility.max(axis=1, keepdims=True)
        acceptable = utility >= best - (self.tolerance * np.abs(best) + self.tolerance_abs)
        first = np.flatnonzero(self.sources == 0)  # own behaviour: the first teacher's nearest candidate
        own = first[np.argmin(((w[:, None] - self.weights[first][None]) ** 2).sum(-1), axis=1)]
        kept = acceptable[np.arange(len(w)), own]
        scale = np.ptp(self.values, axis=0) + 1e-9  # returns' ranges differ by objective (velocity vs energy)
        change = (((self.values[None] - self.values[own][:, None]) / scale) ** 2).sum(-1)
        change[~acceptable] = np.inf
        pick = change.argmin(axis=1)
        target = np.where(kept[:, None], w, self.weights[pick])
        return target.astype(np.float32), np.where(kept, 0, self.sources[pick]), kept


def actor_from_team(agents) -> MultiHeadActor:
    """The shared multi-headed actor of a bundle's agents (bundle.load_team); refuses per-agent trunks (IND)."""
    first = agents[0]
    for a in agents[1:]:
        if any(not (np.array_equal(w, v) and np.array_equal(b, c))
               for (w, b), (v, c) in zip(first.layers[:-1], a.layers[:-1])):
            raise MomaError("the bundle's agents have different trunks (an independent-actors bundle): "
                            "distillation needs the shared multi-headed actor")
    m = first.manifest
    actor = MultiHeadActor(first.input_obs_dim, tuple(a.spec.act_dim for a in agents), first.omega_dim,
                           tuple(int(h) for h in m["network"]["hidden"]))
    load_linears(list(actor.trunk)[::2], first.layers[:-1])
    load_linears(actor.heads, [a.layers[-1] for a in agents])
    return actor


def candidate_map(teachers: list[MultiHeadActor], task_id: str, cfg: DistillConfig, pool: EnvPool) -> TargetMap:
    """Each teacher at cfg.candidates omegas of the selection protocol, from its start states (CANDIDATE_SEED)."""
    from moma_ac.core.training import actor_policy

    selection_omegas(cfg.candidates, teachers[0].n_objectives)  # refused where it meets a reported omega
    sets = [evaluate(actor_policy(t), task_id, cfg.candidates, cfg.candidate_episodes, seed=CANDIDATE_SEED,
                     pool=pool, max_episode_steps=cfg.max_episode_steps, n_utility_weights=0, grid=SELECT.grid)
            for t in teachers]
    sources = np.repeat(np.arange(len(sets)), [len(cs.weights) for cs in sets])
    return TargetMap(np.concatenate([cs.weights for cs in sets]), np.concatenate([cs.returns for cs in sets]),
                     cfg.tolerance, sources, cfg.tolerance_abs)


def by_source(fns: list, source: np.ndarray, *arrays: np.ndarray) -> np.ndarray:
    """Row r of the result is fns[source[r]](the arrays' row r): each teacher's rows in one batch."""
    out = None
    for k, fn in enumerate(fns):
        rows = np.flatnonzero(source == k)
        if len(rows):
            part = fn(*(a[rows] for a in arrays))
            if out is None:
                out = np.empty((len(source), *part.shape[1:]), dtype=part.dtype)
            out[rows] = part
    return out


def actor_fn(actor: MultiHeadActor, noise: tuple[float, np.random.Generator] | None = None):
    """numpy (obs [B, n, o], w [B, d]) -> actions [B, n, a] of the whole actor (the labels' and play's forward);
    noise (std, generator): Gaussian noise added (the env clips to [-1, 1])."""
    @torch.no_grad()
    def act(obs: np.ndarray, w: np.ndarray) -> np.ndarray:
        a = actor(torch.from_numpy(obs), torch.from_numpy(w)).numpy()
        return a if noise is None else a + noise[1].normal(0.0, noise[0], a.shape).astype(np.float32)
    return act


def draw_omegas(rng: np.random.Generator, n: int, d: int, vertex_share: float) -> np.ndarray:
    w = sample_simplex(rng, d, n).astype(np.float64)
    vertex = rng.random(n) < vertex_share
    w[vertex] = np.eye(d)[rng.integers(0, d, vertex.sum())]
    return w.astype(np.float32)


def play(actor: MultiHeadActor, envs: list, play_w: np.ndarray, seeds: list[int],
         noise: tuple[float, np.random.Generator] | None = None) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Episodes of `actor` conditioned on play_w [B, d], with actor_fn's noise: (visited observations [T, n, o],
    episode index of each [T], returns [B, d])."""
    visited, which = [], []

    def record(obs: np.ndarray, live: np.ndarray) -> None:
        visited.append(obs)
        which.append(live)

    returns = run_episodes(actor_fn(actor, noise), envs, play_w, seeds, visit=record)
    return np.concatenate(visited), np.concatenate(which), returns


def play_by_source(actors: list[MultiHeadActor], source: np.ndarray, envs: list, play_w: np.ndarray,
                   seeds: list[int], noise=None) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """play() with episode b played by actors[source[b]]."""
    visited, which, returns = [], [], np.zeros((len(envs), play_w.shape[1]))
    for k, actor in enumerate(actors):
        mine = np.flatnonzero(source == k)
        if len(mine):
            obs, episode, returns[mine] = play(actor, [envs[b] for b in mine], play_w[mine],
                                               [seeds[b] for b in mine], noise)
            visited.append(obs)
            which.append(mine[episode])
    return np.concatenate(visited), np.concatenate(which), returns


def distill(teachers: MultiHeadActor | list[MultiHeadActor], task_id: str, cfg: DistillConfig, progress: bool = True):
    """(student actor, TargetMap, one log row per DAgger round). The student starts as a copy of the first teacher;
    the teachers are not changed."""
    from tqdm import tqdm

    cfg.check()
    teachers = [teachers] if isinstance(teachers, MultiHeadActor) else list(teachers)
    torch.manual_seed(cfg.seed)
    rng = np.random.default_rng(cfg.seed)
    # its own stream: noiseless settings draw exactly what they drew before play_noise existed
    noise = (cfg.play_noise, np.random.default_rng([cfg.seed, 1])) if cfg.play_noise > 0 else None
    d = teachers[0].n_objectives
    pool = EnvPool(task_id, cfg.max_episode_steps)
    targets = candidate_map(teachers, task_id, cfg, pool)
    label_fns = [actor_fn(t.eval()) for t in teachers]
    played_by_teachers = "teacher at the target omegas" if len(teachers) == 1 else "teachers at the targets"
    student = copy.deepcopy(teachers[0]).train()
    opt = torch.optim.Adam(student.parameters(), lr=cfg.learning_rate)
    data_obs, data_w, data_label, log = [], [], [], []
    for it in tqdm(range(cfg.iterations), disable=not progress, unit="round", desc="distilling"):
        w = played_w = draw_omegas(rng, cfg.episodes, d, cfg.vertex_share)
        target_w, source, kept = targets(w)
        seeds = [ROLLOUT_SEED + it * 1000 + k for k in range(cfg.episodes)]
        if it == 0:  # the teachers at the targets
            obs, episode, returns = play_by_source(teachers, source, pool.take(cfg.episodes), target_w, seeds, noise)
        else:
            obs, episode, returns = play(student.eval(), pool.take(cfg.episodes), w, seeds, noise)
        w, target_w, source = w[episode], target_w[episode], source[episode]
        if cfg.omega_relabel:
            extra = draw_omegas(rng, len(obs) * cfg.omega_relabel, d, cfg.vertex_share)
            extra_target, extra_source, _ = targets(extra)
            obs = np.concatenate([obs, np.tile(obs, (cfg.omega_relabel, 1, 1))])
            w, target_w = np.concatenate([w, extra]), np.concatenate([target_w, extra_target])
            source = np.concatenate([source, extra_source])
        data_label.append(torch.from_numpy(by_source(label_fns, source, obs, target_w)))
        data_obs.append(torch.from_numpy(obs))
        data_w.append(torch.from_numpy(w))
        loss = fit(student.train(), opt, torch.cat(data_obs), torch.cat(data_w), torch.cat(data_label), cfg)
        log.append({"round": it, "played_by": "student" if it else played_by_teachers,
                    "samples": int(sum(len(o) for o in data_obs)), "kept_share": float(kept.mean()),
                    "mean_utility": float((played_w * returns).sum(1).mean()), "loss": loss})
    return student.eval(), targets, log


def fit(student: MultiHeadActor, opt, obs, w, label, cfg: DistillConfig) -> float:
    """cfg.epochs passes of minibatch MSE(student(o, w), label); the last epoch's mean loss."""
    n = len(obs)
    for _ in range(cfg.epochs):
        order, total = torch.randperm(n), 0.0
        for start in range(0, n, cfg.batch_size):
            idx = order[start:start + cfg.batch_size]
            loss = torch.nn.functional.mse_loss(student(obs[idx], w[idx]), label[idx])
            opt.zero_grad()
            loss.backward()
            opt.step()
            total += loss.item() * len(idx)
    return total / n


def settings_record(cfg: DistillConfig) -> dict:
    return {**asdict(cfg), "candidate_protocol": SELECT.name, "candidate_grid": SELECT.grid,
            "candidate_seed": CANDIDATE_SEED, "rollout_seed": ROLLOUT_SEED}
