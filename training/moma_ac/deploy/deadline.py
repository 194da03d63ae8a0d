"""Realtime deadlines, counted in ticks (control periods), never in wall time.

A realtime sim ticks once per control period. At tick k it applies the answers it holds, steps, and publishes
the observation of tick k + 1 (`observation n` = the state tick n steps from; its stamp is n control periods of
sim time, `stamp_ns`). The answer to observation n is due at tick n, the next tick after its publication, where it
is applied: "the answer to tick k is due at tick k + 1". With a deadline of P periods (`deadline_periods`; 1 by
default) an answer to observation n may still be applied at ticks n .. n + P - 1, while no newer answer came: that
is how long a last command may be held. A miss is decided per agent per tick: at tick k the agent holds no answer
to an observation of k - P + 1 .. k.

What a tick applies per agent (`Deadlines.commands`): APPLY its answer when it did not miss; HOLD the last command
applied for at most `hold_periods` missed ticks in a row (default 1); then SAFE, the safe action
(moma_ac.deploy.safe_stop), until the agent answers in time again. So the last answer applied at tick k is held at
ticks k + 1 .. k + hold_periods, and tick k + hold_periods + 1 applies the safe action.

Lockstep has no ticks: it waits `action_timeout` seconds for every answer (`resolve_action_timeout`).
"""
from __future__ import annotations

import math

import numpy as np

MODE_DEFAULT = 0.0  # action_timeout = 0: the mode's default (resolve_action_timeout)
LOCKSTEP_WAIT_S = 0.5  # lockstep's default wait for every agent's answer


def resolve_action_timeout(action_timeout_s: float, mode: str, period_s: float) -> float:
    """The action_timeout in seconds that `mode` applies: as given, or for MODE_DEFAULT, one control period
    (`period_s`, wall seconds) in realtime and LOCKSTEP_WAIT_S in lockstep."""
    if not (math.isfinite(action_timeout_s) and action_timeout_s >= 0):
        raise ValueError(f"action_timeout must be >= 0 (0 = the mode's default), got {action_timeout_s!r}")
    if action_timeout_s != MODE_DEFAULT:
        return float(action_timeout_s)
    return float(period_s) if mode == "realtime" else LOCKSTEP_WAIT_S


def deadline_periods(action_timeout_s: float, period_s: float) -> int:
    """Ticks an answer may take, at least 1: the answer to the observation published at tick k must be there at
    tick k + ceil(action_timeout / period) (a timeout of one period: at tick k + 1, the tick it is applied at)."""
    if not period_s > 0:
        raise ValueError(f"the control period must be > 0, got {period_s!r}")
    return max(1, math.ceil(action_timeout_s / period_s - 1e-9))  # 1e-9: 0.05 / 0.05 is one period, not two


def stamp_ns(observation: int, control_dt: float) -> int:
    """The stamp (sim time, ns) of observation `observation`: that many control periods."""
    return int(round(observation * control_dt * 1e9))


def observation_of(stamp: int, control_dt: float) -> int | None:
    """The observation index a stamp belongs to, or None when no observation has that stamp."""
    n = int(round(stamp / (control_dt * 1e9)))
    return n if n >= 0 and stamp_ns(n, control_dt) == stamp else None


class Deadlines:
    """Per agent: the newest observation it answered, and per tick whether its answer was there (a miss)."""

    FRESH, LATE, STALE = "fresh", "late", "stale"

    APPLY, HOLD, SAFE = 0, 1, 2  # what a tick applies per agent (`commands`)

    def __init__(self, n_agents: int, periods: int = 1, hold_periods: int = 1):
        if n_agents < 1 or periods < 1 or hold_periods < 0:
            raise ValueError(f"need n_agents >= 1, periods >= 1 and hold_periods >= 0, got {n_agents}, {periods}, "
                             f"{hold_periods}")
        self.periods, self.hold_periods = int(periods), int(hold_periods)
        self.answered = np.full(n_agents, -1, dtype=np.int64)  # observation index of the answer held (-1: none)
        self.misses = np.zeros(n_agents, dtype=np.int64)  # lifetime misses
        self.misses_in_a_row = np.zeros(n_agents, dtype=np.int64)  # consecutive ticks without an answer in time

    def answer(self, agent: int, observation: int, next_tick: int) -> str:
        """Agent `agent` answered observation `observation`, arriving before tick `next_tick` runs. FRESH: held
        for that tick; LATE: held, but past its deadline (it will not be applied: next_tick is beyond
        observation + periods - 1); STALE: not newer than the answer held, or from the future (ignored).
        The caller keeps the answer's action for FRESH and LATE (the newest answer is the one held)."""
        if observation > next_tick or observation <= self.answered[agent]:
            return self.STALE
        self.answered[agent] = observation
        return self.FRESH if next_tick - observation < self.periods else self.LATE

    def tick(self, k: int) -> np.ndarray:
        """Tick k runs: which agents miss it (bool per agent), counted. An agent misses unless its answer held
        is to an observation of k - periods + 1 .. k."""
        missed = (self.answered < 0) | (k - self.answered >= self.periods) | (self.answered > k)
        self.misses += missed
        self.misses_in_a_row = np.where(missed, self.misses_in_a_row + 1, 0)
        return missed

    def commands(self) -> np.ndarray:
        """After `tick`: per agent APPLY (answered in time), HOLD (a miss, at most hold_periods in a row: the last
        command applied stays) or SAFE (more misses in a row: the safe action)."""
        return np.where(self.misses_in_a_row == 0, self.APPLY,
                        np.where(self.misses_in_a_row <= self.hold_periods, self.HOLD, self.SAFE))

    def all_answered(self, k: int) -> bool:
        """Every agent holds an answer to observation k or later (a sim waits for this before its first tick, and
        after an e-stop is released, so that it never steps on commands nobody gave)."""
        return bool((self.answered >= k).all())
