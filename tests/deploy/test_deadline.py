"""Realtime deadlines by ticks (moma_ac.deploy.deadline, issue 39 item 3): the answer to the observation published
at tick k is due at tick k + 1; a miss is an answer not there at its tick. No wall clock anywhere."""
import numpy as np
import pytest

from moma_ac.deploy.deadline import (LOCKSTEP_WAIT_S, MODE_DEFAULT, Deadlines, deadline_periods, observation_of,
                                     resolve_action_timeout, stamp_ns)


def test_the_default_timeout_is_one_period_in_realtime_and_the_wait_in_lockstep():
    assert resolve_action_timeout(MODE_DEFAULT, "realtime", 0.05) == 0.05
    assert resolve_action_timeout(MODE_DEFAULT, "lockstep", 0.05) == LOCKSTEP_WAIT_S == 0.5
    assert resolve_action_timeout(0.3, "realtime", 0.05) == resolve_action_timeout(0.3, "lockstep", 0.05) == 0.3
    for bad in (-0.1, float("nan"), float("inf")):
        with pytest.raises(ValueError, match="action_timeout must be >= 0"):
            resolve_action_timeout(bad, "realtime", 0.05)


@pytest.mark.parametrize("timeout, period, periods", [
    (0.05, 0.05, 1), (0.008, 0.008, 1), (1e-3, 0.05, 1),  # one period or less: due at the next tick
    (0.051, 0.05, 2), (0.1, 0.05, 2), (0.5, 0.05, 10), (0.5, 0.008, 63)])
def test_deadline_periods_round_up_to_whole_ticks(timeout, period, periods):
    assert deadline_periods(timeout, period) == periods


def test_stamps_and_observation_indices_round_trip():
    for dt in (0.05, 0.008, 0.01):
        for n in (0, 1, 7, 999, 123_456):
            assert observation_of(stamp_ns(n, dt), dt) == n
    assert observation_of(stamp_ns(3, 0.05) + 1, 0.05) is None  # not any observation's stamp
    assert observation_of(-stamp_ns(3, 0.05), 0.05) is None


def test_an_agent_answering_every_observation_before_the_next_tick_never_misses():
    d = Deadlines(2, periods=1)
    for k in range(100):  # observation k published at the end of tick k - 1, answered, then tick k
        assert d.answer(0, k, next_tick=k) == Deadlines.FRESH
        assert d.answer(1, k, next_tick=k) == Deadlines.FRESH
        assert not d.tick(k).any()
    assert d.misses.tolist() == [0, 0]


def test_misses_are_exactly_the_ticks_whose_answer_is_absent_or_late():
    """Agent 1: tick k % 3 == 0 never answered, k % 3 == 1 answered one tick late (after tick k ran), else on
    time. With one period it misses exactly the first two kinds; agent 0 answers every tick and never misses."""
    d = Deadlines(2, periods=1)
    missed, late = [], []
    for k in range(30):
        if k % 3 == 2 and k >= 1:  # the late answer to k - 1 arrives first, then the one to k, before tick k
            late.append(d.answer(1, k - 1, next_tick=k))
        d.answer(0, k, next_tick=k)
        if k % 3 == 2:
            assert d.answer(1, k, next_tick=k) == Deadlines.FRESH
        m = d.tick(k)
        assert not m[0]
        if m[1]:
            missed.append(k)
    assert missed == [k for k in range(30) if k % 3 in (0, 1)]
    assert late == [Deadlines.LATE] * 10
    assert d.misses.tolist() == [0, 20]


def test_a_late_answer_older_than_the_one_held_is_stale_and_changes_nothing():
    d = Deadlines(1)
    assert d.answer(0, 5, next_tick=5) == Deadlines.FRESH
    assert d.answer(0, 4, next_tick=5) == Deadlines.STALE  # out of order: the newer answer stays held
    assert d.answer(0, 5, next_tick=5) == Deadlines.STALE  # a repeat
    assert d.answer(0, 6, next_tick=5) == Deadlines.STALE  # an observation not yet published
    assert d.answered.tolist() == [5] and not d.tick(5).any()


def test_a_longer_deadline_holds_the_last_command_for_its_periods_then_misses():
    """periods = 3: the answer to observation 10 is applied at ticks 10, 11, 12 and missed from tick 13."""
    d = Deadlines(1, periods=3)
    assert d.answer(0, 10, next_tick=10) == Deadlines.FRESH
    assert [bool(d.tick(k)[0]) for k in range(10, 16)] == [False, False, False, True, True, True]
    assert d.misses_in_a_row.tolist() == [3]
    assert d.answer(0, 14, next_tick=16) == Deadlines.FRESH  # 16 - 14 < 3: still applicable at tick 16
    assert not d.tick(16)[0] and d.misses_in_a_row.tolist() == [0]
    assert d.answer(0, 15, next_tick=18) == Deadlines.LATE  # 18 - 15 >= 3: past its last tick
    assert d.tick(18)[0]


def test_before_the_first_answer_every_tick_is_a_miss_and_counts_are_per_agent():
    d = Deadlines(3)
    for k in range(4):
        d.answer(2, k, next_tick=k)
        assert d.tick(k).tolist() == [True, True, False]
    assert d.misses.tolist() == [4, 4, 0] and d.misses_in_a_row.tolist() == [4, 4, 0]
    assert isinstance(d.tick(4), np.ndarray)
    with pytest.raises(ValueError):
        Deadlines(2, periods=0)


def test_a_dead_agent_is_held_for_hold_periods_then_gets_the_safe_action():
    """Issue 37 item 5, by ticks: agent 1 answers up to observation 4 and then never again. Its last answer is
    applied at tick 4, held at tick 5 (hold_periods 1), and tick 6 = 4 + hold_periods + 1 applies the safe action,
    until it answers in time again."""
    d = Deadlines(2, periods=1, hold_periods=1)
    kinds = []
    for k in range(10):
        d.answer(0, k, next_tick=k)
        if k <= 4 or k >= 8:
            d.answer(1, k, next_tick=k)
        d.tick(k)
        kinds.append(int(d.commands()[1]))
        assert d.commands()[0] == Deadlines.APPLY
    A, H, S = Deadlines.APPLY, Deadlines.HOLD, Deadlines.SAFE
    assert kinds == [A, A, A, A, A, H, S, S, A, A]


@pytest.mark.parametrize("hold, expected", [(0, [2, 2, 2, 2]), (1, [1, 2, 2, 2]), (2, [1, 1, 2, 2]), (3, [1, 1, 1, 2])])
def test_hold_periods_bound_how_long_a_last_command_is_held(hold, expected):
    d = Deadlines(1, periods=1, hold_periods=hold)
    d.answer(0, 0, next_tick=0)
    d.tick(0)
    got = []
    for k in range(1, 5):  # no answer after observation 0: misses 1, 2, 3, 4 in a row
        d.tick(k)
        got.append(int(d.commands()[0]))  # 1 = HOLD, 2 = SAFE
    assert got == expected


def test_all_answered_waits_for_every_agent_s_answer_to_the_current_observation():
    d = Deadlines(3)
    assert not d.all_answered(0)
    d.answer(0, 0, next_tick=0)
    d.answer(2, 0, next_tick=0)
    assert not d.all_answered(0)
    d.answer(1, 0, next_tick=0)
    assert d.all_answered(0) and not d.all_answered(1)
    with pytest.raises(ValueError, match="hold_periods >= 0"):
        Deadlines(1, hold_periods=-1)
