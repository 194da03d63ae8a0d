"""A safe stop (issue 37 item 5), with real processes, asserted by ticks on what a separate process sees on
/joint_states (effort = MuJoCo's actuator force, gear x control, of the step that led to that state): the realtime
sim does not step before every agent answered; an agent killed mid-run has its last command held for hold_periods
ticks, then its joints get the safe action; ~/estop stops stepping at once and latches until released.

The sim ticks at 5 Hz (HalfCheetah-2x3, realtime_factor 0.25): the scripted agents answer well within 200 ms."""
import threading

from sensor_msgs.msg import JointState
from std_srvs.srv import SetBool

from moma_ac import task_spec
from moma_ac.deploy.deadline import observation_of

from ros_graph import PY, REPO, SimRounds, sim_cmd

SCRIPTED = str(REPO / "tests" / "helpers" / "scripted_agent.py")
DIES_AFTER = 25  # agent 1 answers observations 0 .. 25, then SIGKILLs itself
HOLD = 1  # hold_periods


class JointStates:
    """/moma/joint_states by observation index: {n: {joint: effort}} (the state after tick n - 1's command)."""

    def __init__(self, lis, dt):
        self.by_tick, self.lock, self.dt = {}, threading.Lock(), dt
        lis.node.create_subscription(JointState, "/moma/joint_states", self.on_state, 10_000)

    def on_state(self, m):
        n = observation_of(m.header.stamp.sec * 1_000_000_000 + m.header.stamp.nanosec, self.dt)
        with self.lock:
            self.by_tick[n] = dict(zip(m.name, m.effort))

    def last(self):
        with self.lock:
            return max(self.by_tick, default=-1)

    def command(self, tick, joints):
        """The efforts applied at `tick` on `joints` (seen in the state of observation tick + 1), None if unseen."""
        with self.lock:
            e = self.by_tick.get(tick + 1)
        return None if e is None else [round(e[j], 6) for j in joints]


def scripted(agent, *flags):
    return [PY, SCRIPTED, "--task", "HalfCheetah-2x3", "--agent", str(agent), *flags]


def test_no_step_before_all_agents_then_hold_then_safe_action_then_estop(ros):
    procs, lis = ros
    spec = task_spec("HalfCheetah-2x3")
    states, rounds = JointStates(lis, spec.control_dt), SimRounds(lis)
    procs.start("sim", sim_cmd(mode="realtime", realtime_factor=0.25, max_episode_steps=100000, hold_periods=HOLD,
                               safe_action="zero"))
    procs.start("agent_0", scripted(0, "--control", "0.3"))
    # agent 0 answers, agent 1 is not there: the sim waits (two diagnostics rounds, 5 ticks each), no step
    waiting = lambda r: r.get("waiting_for_agents") == "[1]"
    lis.wait_for(lambda: rounds.count(waiting) >= 3, 60, "three diagnostics rounds of the sim waiting for agent 1")
    assert rounds.count(lambda r: r["steps"] != "0") == 0 and states.last() <= 0, rounds.rounds

    procs.start("agent_1", scripted(1, "--control", "0.5", "--die-after", str(DIES_AFTER)))
    lis.wait_for(lambda: states.last() >= DIES_AFTER + HOLD + 8, 120, "ticks past agent 1's death")
    assert procs.procs["agent_1"].wait(timeout=10) == -9  # it killed itself after answering observation DIES_AFTER
    a0, a1 = spec.agents[0].actuated_joints, spec.agents[1].actuated_joints
    timeline = [(k, states.command(k, a1), states.command(k, a0)) for k in range(DIES_AFTER - 3, DIES_AFTER + HOLD + 6)]
    print("tick, agent 1's efforts, agent 0's efforts:", *timeline, sep="\n  ")
    # the last answer (observation 25) is applied at tick 25, held at tick 26, and from tick 27 = 25 + HOLD + 1 on
    # agent 1's joints get the safe action (zero: no force); agent 0 keeps acting
    assert states.command(DIES_AFTER + 1, a1) == states.command(DIES_AFTER, a1)
    for k in range(DIES_AFTER + HOLD + 1, DIES_AFTER + HOLD + 7):
        assert states.command(k, a1) == [0.0] * len(a1), timeline
        assert all(abs(e) > 1.0 for e in states.command(k, a0)), timeline  # gear x 0.3, whatever the gear
    assert any(abs(e) > 1.0 for e in states.command(DIES_AFTER, a1) or []) or \
        states.command(DIES_AFTER, a1) == [0.0] * len(a1)  # tick 25 applied the answer, or was already safe
    lis.wait_for(lambda: lis.levels.get("sim/agent_1") == 2 and "safe_stops" in lis.diag.get("sim/agent_1", {}), 20,
                 "the sim reporting ERROR for agent 1")
    assert int(lis.diag["sim/agent_1"]["safe_stops"]) == 1 and lis.levels.get("sim/agent_0") == 0

    # e-stop: no step after the one the answer names, until released
    answer = lis.call(SetBool, "/moma/sim/estop", SetBool.Request(data=True))
    assert answer.success and answer.message.startswith("ESTOP latched at step "), answer.message
    stopped_at = int(answer.message.rsplit(" ", 1)[1])
    lis.wait_for(lambda: lis.levels.get("sim") == 2 and lis.diag["sim"].get("estop") == "True", 20, "ESTOP on /diagnostics")
    lis.wait_for(lambda: rounds.count(lambda r: r["estop"] == "True") >= 3, 30, "three rounds e-stopped")
    assert states.last() <= stopped_at and {r["steps"] for r in rounds.rounds if r["estop"] == "True"} == {str(stopped_at)}
    assert lis.call(SetBool, "/moma/sim/pause", SetBool.Request(data=False)).success  # pause cannot undo it
    assert lis.diag["sim"]["estop"] == "True" and states.last() <= stopped_at
    released = lis.call(SetBool, "/moma/sim/estop", SetBool.Request(data=False))
    assert released.success and released.message.startswith("released"), released.message
    # agent 1 is dead: after the release the sim waits for every agent's answer again, so it stays stopped
    lis.wait_for(lambda: lis.diag["sim"].get("waiting_for_agents") == "[1]" and lis.diag["sim"]["estop"] == "False",
                 20, "the released sim waiting for agent 1")
    procs.start("agent_1_again", scripted(1, "--control", "0.5"))
    lis.wait_for(lambda: states.last() > stopped_at + 5, 60, "stepping again once agent 1 answers")
    assert procs.procs["sim"].poll() is None
