"""sim_node: steps a MOMA-MuJoCo task (moma_ac.core.testbed) and talks to one policy node per agent.

lockstep: publish every agent's observation (moma_interfaces/AgentObservation: stamp = sim time; sim_run = this
process's run id, so that agents tell a restarted sim's stamps from a dead one's late messages), wait until each
agent answered that stamp with the same omega (AgentAction.preference), or action_timeout (then zero torque for
the missing agent), step.
realtime: a timer at the control rate steps once per tick with each agent's answer held; the answer to the
observation published at tick k is due at tick k + 1, where it is applied (action_timeout, default one period;
moma_ac.deploy.deadline counts by ticks): an agent without an answer in time misses that tick; its last command is
held for at most hold_periods missed ticks in a row, then it gets the safe action (safe_action: zero, damping,
hold_pose; moma_ac.deploy.safe_stop) and /diagnostics says ERROR. Neither mode steps before every agent answered
(start-up, and after an e-stop is released). ~/estop (std_srvs/SetBool) stops stepping at once, latched until
released with false. Observations and actions are best effort, depth 1 there (control_qos), reliable in lockstep.

The sim owns omega: parameter `preference` (set by `ros2 param set`, i.e. the SetParameters service, or
by any publisher on `preference`, latched or volatile: `ros2 topic pub`, rqt, Foxglove, moma-pref) is
validated here and republished latched on `active_preference`, which is all the agents listen to; an
agent (re)started mid-run gets the current omega. In lockstep an answer acting with another omega is asked
again; after action_timeout that agent gets zero torque for the step, counted, and /diagnostics says ERROR.
"""
from __future__ import annotations

import functools
import json
import time
import uuid
from collections import deque

import numpy as np
from diagnostic_msgs.msg import DiagnosticArray
from rcl_interfaces.msg import SetParametersResult
from rclpy.clock import Clock, ClockType
from rclpy.duration import Duration
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.task import Future
from rosgraph_msgs.msg import Clock as ClockMsg
from sensor_msgs.msg import JointState
from std_msgs.msg import Float32MultiArray, String
from tf2_msgs.msg import TFMessage
from visualization_msgs.msg import MarkerArray

from moma_interfaces.msg import AgentAction, AgentObservation, EpisodeSummary, ObjectiveVector
from std_srvs.srv import SetBool, Trigger

from moma_ac.deploy import bundle as bundles, deadline, robot_model, safe_stop, scene
import moma_ac
from moma_ac.util.errors import MomaError
from moma_ac.deploy.joint_state import JointStateEncoder, ObservationEncoder, preference_key, to_float64_field, validate_action
from moma_ac.deploy.omega import validate
from moma_common import graph
from moma_common.diagnostics import ERROR, WARN, WINDOW_S, Counters, diagnostic_array
from moma_common.inputs import Inputs
from moma_common.parameters import declare
from moma_common.spin import StartupError, run_node

RESEND_S = 0.2  # before an agent's first answer, the observation is re-sent at this period
MISSES_ERROR = 3  # deadline misses of one agent within diagnostics.WINDOW_S that make its status ERROR
RATE_WINDOW = 2  # diagnostics ticks (1 s each) that step_rate is measured over: 0 two seconds after stepping stops


class SimNode(Node):
    def __init__(self):
        super().__init__(graph.SIM_NODE, namespace=graph.DEFAULT_NAMESPACE)  # -r __ns:=/robot2 moves it all
        if self.get_parameter("use_sim_time").value:
            raise StartupError("use_sim_time is not allowed on the sim: it is the source of /clock (consumers may "
                               "set use_sim_time; the sim's own watchdogs run on a steady clock)")
        p = functools.partial(declare, self)
        self.task = p("task", "HalfCheetah-2x3", f"task id ({', '.join(moma_ac.TASKS)})")
        self.seed = p("seed", 0, "episode k is reset with seed + k", low=0)
        self.mode = p("mode", "lockstep", "lockstep (wait for every agent's answer) or realtime (step at the "
                      "control rate with the latest answers)")
        self.action_timeout = p("action_timeout", deadline.MODE_DEFAULT, "seconds an answer may take; 0 = the mode's "
                                "default. lockstep: the wait for every answer (default 0.5 s), then zero torque; "
                                "realtime: the answer to the observation of tick k must be there at tick k + "
                                "ceil(action_timeout / period) (default one period: at tick k + 1, where it is "
                                "applied), else that tick is a miss (zero torque)", low=0.0, high=3600.0)
        self.control_qos = p("control_qos", "", "observations and actions: best_effort (depth 1) or reliable; '' = "
                             "the mode's: reliable in lockstep, best_effort in realtime")
        self.episodes = p("episodes", 0, "episodes to run, then exit 0 (0 = forever)", low=0)
        self.realtime_factor = p("realtime_factor", 1.0, "realtime mode: control rate x this", low=1e-3, high=1e3)
        max_steps = p("max_episode_steps", 1000, "episode length (truncation)", low=1)
        hold_periods = p("hold_periods", 1, "realtime: missed ticks in a row an agent's last command is held for, "
                         "then the safe action (0 = the safe action at the first miss)", low=0, high=1000)
        safe_kind = p("safe_action", "zero", "what an agent's joints get after hold_periods missed ticks (lockstep: "
                      "for a missing answer): zero (no torque), damping (-safe_gain x joint velocity, clipped) or "
                      "hold_pose (PD hold of the joint angles at the first safe tick)")
        safe_gain = p("safe_gain", safe_stop.DAMPING_GAIN, "damping / hold_pose: control per rad/s of joint "
                      "velocity", low=0.0, high=1e3)
        self.frame_prefix = p("frame_prefix", graph.frame_prefix(self.get_namespace()), "prefix of every TF frame id "
                              "(world, odom, base_link, the links), as robot_state_publisher's: by default '' in /moma, "
                              "else the namespace and a slash (robot2/ in /robot2), so that stacks have disjoint trees")
        self.publish_clock = p("publish_clock", True, "publish sim time on /clock (global); with several stacks on "
                               "one domain let one of them publish it: two sources make /clock jump backwards")
        self.markers_hz = p("markers_hz", 30.0, "MarkerArray of the MuJoCo geoms on `markers` at most this often "
                            "(wall time; 0 = every step)", low=0.0, high=1e4)
        if self.mode not in ("lockstep", "realtime"):
            raise StartupError(f"mode must be 'lockstep' or 'realtime', got {self.mode!r}")
        if not self.action_timeout >= 0 or not self.realtime_factor > 0 or self.episodes < 0 or max_steps < 1:
            raise StartupError("action_timeout must be >= 0 (0 = the mode's default), realtime_factor > 0, "
                               "episodes >= 0, max_episode_steps >= 1")
        try:
            self.control_qos = graph.control_reliability(self.mode, self.control_qos)
        except ValueError as e:
            raise StartupError(str(e)) from None
        try:
            self.env = moma_ac.make_env(self.task, max_episode_steps=max_steps)
        except MomaError as e:
            raise StartupError(str(e)) from None
        self.spec = self.env.spec
        self.period = self.spec.control_dt / self.realtime_factor  # realtime: wall seconds per tick
        self.action_timeout = deadline.resolve_action_timeout(self.action_timeout, self.mode, self.period)
        self.encoders = [ObservationEncoder(a, *self.env.joint_addresses()) for a in self.spec.agents]
        try:
            self.safe = [safe_stop.SafeAction(safe_kind, a.actuated_joints, *self.env.joint_addresses(), gain=safe_gain)
                         for a in self.spec.agents]
        except MomaError as e:
            raise StartupError(str(e)) from None
        # messages built once and refilled every step (publish serialises synchronously): no per-step
        # construction, and the constant joint names are set once
        self.run_id = uuid.uuid4().hex[:12]
        self.obs_msgs = [AgentObservation(name=list(e.names), sim_run=self.run_id) for e in self.encoders]
        self.clock_msg = ClockMsg()
        self.reward_msg = ObjectiveVector(objectives=list(self.spec.objectives))
        n, ns = self.spec.n_agents, graph.RELATIVE
        self.counters = [Counters(graph.status_name(self, f"agent_{i}")) for i in range(n)]
        self.sim_counters = Counters(graph.status_name(self))
        self.inputs = Inputs(self, self.sim_counters)  # every external input: refused and counted, never fatal
        # lockstep keeps a history for readers that fall behind (a recorder); in realtime only the newest matters
        control_qos = graph.control_profile(self.control_qos, graph.LOCKSTEP.depth if self.mode == "lockstep" else 1)
        self.obs_pubs = [self.create_publisher(AgentObservation, graph.observation_topic(ns, i), control_qos)
                         for i in range(n)]
        for i in range(n):
            self.inputs.subscription(AgentAction, graph.action_topic(ns, i), lambda m, i=i: self.on_action(i, m),
                                     control_qos, "rejected_actions", name="actions", counters=self.counters[i])
        # omega's owner listens volatile: every publisher matches, latched (moma-pref) or volatile (ros2 topic
        # pub's default, rqt, Foxglove); the owner itself is what keeps omega for late joiners (active_preference)
        self.inputs.subscription(Float32MultiArray, graph.preference_topic(ns), self.on_preference, graph.PREFERENCE_IN,
                                 "rejected_preferences", name="preference")
        self.active_pub = self.create_publisher(Float32MultiArray, graph.active_preference_topic(ns), graph.LATCHED)
        # its verdict on every request, accepted or refused with the reason (moma-pref and the dashboard wait for it)
        self.verdict_pub = self.create_publisher(String, graph.preference_verdict_topic(ns), graph.VERDICTS)
        self.request = ("startup", "")  # (source, request id) of the preference being set
        # ids of the last requests: a request sent again (best effort: its sender cannot know it arrived) is judged once
        self.request_ids = deque(maxlen=64)
        # requests on `preference` are coalesced: the callback keeps the newest (values, id); the control tick
        # applies it, at most once per tick, and a request replaced before its tick gets "superseded by <id>"
        self.pending_preference = None
        self.reward_pub = self.create_publisher(ObjectiveVector, graph.topic(ns, "reward"), graph.LOCKSTEP)
        self.episode_pub = self.create_publisher(String, graph.topic(ns, "episode"), graph.EPISODES)  # JSON
        self.summary_pub = self.create_publisher(EpisodeSummary, graph.topic(ns, "episode_summary"), graph.EPISODES)
        self.clock_pub = self.create_publisher(ClockMsg, "/clock", 10) if self.publish_clock else None
        self.setup_robot_topics(ns)
        self.diag_pub = self.create_publisher(DiagnosticArray, "/diagnostics", 10)
        self.inputs.service(Trigger, "~/reset", self.on_reset)
        self.inputs.service(SetBool, "~/pause", self.on_pause)
        self.estopped = False  # ~/estop: no stepping until released
        self.inputs.service(SetBool, "~/estop", self.on_estop)
        self.done = Future()
        self.episode, self.total_steps = 0, 0
        # start paused (`-p paused:=true`) to attach monitors or recorders before the first step; the ~/pause
        # service and `ros2 param set /moma/sim paused false` both change it
        self.paused = declare(self, "paused", False, "true: the sim does not step (answers wait for the "
                              "unpause); the ~/pause service sets it too", read_only=False)
        d = self.spec.n_objectives
        # the active bundle: its path, set by `ros2 param set` (verified here, then announced) or followed from
        # announcements on policy_bundle (moma-announce, the trainer node); the sim republishes it latched, so an
        # agent restarted mid-run loads the current bundle, not its start-up one
        self.bundle_pub = self.create_publisher(String, graph.bundle_topic(ns), graph.LATCHED)
        self.inputs.subscription(String, graph.bundle_topic(ns), self.on_bundle_announced, graph.LATCHED,
                                 "rejected_bundles", name="policy_bundle")
        declare(self, "policy_bundle", "", "path of the active policy bundle ('' = each agent's start-up bundle); "
                "setting it verifies every agent's file and hot-swaps all agents", read_only=False)
        declare(self, "preference", [1.0 / d] * d, f"omega: {d} values (objectives {', '.join(self.spec.objectives)}),"
                " finite, >= 0, summing to 1 (a point of the simplex; anything else is refused, never normalised); "
                "sent to every agent on active_preference, the verdict on preference_verdict", read_only=False)
        self.announced_bundle = ""
        self.add_on_set_parameters_callback(self.check_parameters)
        self.add_post_set_parameters_callback(self.apply_parameters)
        try:  # given at start-up (-p preference:=..., moma-stack up --preference): the same rule, one line if refused
            validate(self.get_parameter("preference").value, d)
        except MomaError as e:
            raise StartupError(str(e)) from None
        self.apply_preference(self.get_parameter("preference").value)
        self.request = ("parameter", "")  # from now on: `ros2 param set`, unless on_preference says otherwise
        if self.get_parameter("policy_bundle").value:  # given at start-up: checked and announced like a later set
            initial = self.get_parameter("policy_bundle")
            reason = self.check_parameters([initial]).reason
            if reason:
                raise StartupError(reason)
            self.apply_parameters([initial])
        self.answered_once = [False] * n
        self.last_keys = [None] * n  # the omega (preference_key) of each agent's latest valid action
        self.actions = np.zeros((n, self.spec.act_dim))
        # realtime: which answer each agent holds and which tick it misses, counted by ticks
        self.deadlines = deadline.Deadlines(n, deadline.deadline_periods(self.action_timeout, self.period), hold_periods)
        self.applied = np.zeros((n, self.spec.act_dim))  # the command each agent's joints got at the last step
        self.safe_since = [None] * n  # the tick an agent's safe action began (None: it is not in its safe action)
        self.waiting_for_agents = True  # realtime: no tick until every agent answered the current observation
        # step_rate: steps over the last RATE_WINDOW diagnostics ticks of wall time, updated at each tick
        self.rate_samples = deque([(time.monotonic(), 0)], maxlen=RATE_WINDOW + 1)
        self.step_rate = 0.0
        self.round_trips = deque(maxlen=2000)  # lockstep: observation published -> last answer, seconds
        self.agent_round_trips = [deque(maxlen=2000) for _ in range(n)]  # lockstep: -> this agent's answer
        self.start_episode()
        # watchdogs, re-sends and the realtime rate run on a steady clock: the ROS clock is what this node publishes
        steady = Clock(clock_type=ClockType.STEADY_TIME)
        if self.mode == "lockstep":
            self.create_timer(min(0.01, self.action_timeout / 4), self.lockstep_tick, clock=steady)
        else:
            self.create_timer(self.period, self.realtime_tick, clock=steady)
        self.create_timer(1.0, self.publish_diagnostics, clock=steady)
        self.get_logger().info(f"{self.task}: {n} agents, mode {self.mode}, node {self.get_fully_qualified_name()}, "
                               f"seed {self.seed}")

    # --- episode bookkeeping ---
    def start_episode(self) -> None:
        self.env.reset_arrays(seed=self.seed + self.episode)
        self.ep_return = np.zeros(self.spec.n_objectives)
        self.ep_steps, self.ep_misses = 0, [0] * self.spec.n_agents
        self.ep_segments = []  # [first step, omega] each time the omega the team acts with changes in the episode
        self.publish_observations()

    def finish_episode(self, terminated: bool, reason: str = "") -> None:
        keys = set(self.last_keys)
        # the omega the agents acted with (their answers' preference) when they agree; else the owner's
        acting = keys.pop() if len(keys) == 1 and None not in keys else None
        preference = [round(x, 6) for x in acting] if acting else self.preference
        summary = {"episode": self.episode, "seed": self.seed + self.episode, "steps": self.ep_steps,
                   "return": self.ep_return.tolist(), "terminated": terminated, "preference": preference,
                   "deadline_misses": self.ep_misses, "mode": self.mode, "task": self.task,
                   "preference_segments": [[k, [round(x, 6) for x in w]] for k, w in self.ep_segments]}
        if reason:
            summary["reason"] = reason
        self.episode_pub.publish(String(data=json.dumps(summary)))
        typed = EpisodeSummary(task=self.task, mode=self.mode, episode=self.episode, seed=self.seed + self.episode,
                               steps=self.ep_steps, terminated=bool(terminated), reason=reason,
                               objectives=list(self.spec.objectives), returns=self.ep_return.tolist(),
                               preference=list(acting or self.preference_key), deadline_misses=self.ep_misses)
        graph.ns_to_stamp(self.stamp_ns, typed.header.stamp)
        self.summary_pub.publish(typed)
        self.get_logger().info(f"episode {self.episode}: return {np.round(self.ep_return, 2).tolist()} "
                               f"in {self.ep_steps} steps (preference {summary['preference']})")
        self.episode += 1
        if self.episodes and self.episode >= self.episodes:
            for pub in (self.episode_pub, self.summary_pub):  # deliver the summaries before exiting
                pub.wait_for_all_acked(Duration(seconds=2.0))
            self.done.set_result(0)
            return
        self.start_episode()

    def publish_observations(self, resend: bool = False) -> None:
        """Observation of the current step to every agent (resend: the same step asked again)."""
        if not resend:
            self.disagree_since = None
        self.stamp_ns = deadline.stamp_ns(self.total_steps, self.spec.control_dt)  # observation n: n periods
        self.answers = [None] * self.spec.n_agents  # (preference key, torques) per agent for this stamp
        self.published_at = time.monotonic()
        qpos, qvel = self.env.raw_state()
        for i, encoder in enumerate(self.encoders):
            msg = self.obs_msgs[i]
            graph.ns_to_stamp(self.stamp_ns, msg.header.stamp)
            position, velocity = encoder.encode(qpos, qvel)
            msg.position, msg.velocity = to_float64_field(position), to_float64_field(velocity)
            self.obs_pubs[i].publish(msg)
        if self.clock_pub is not None:
            graph.ns_to_stamp(self.stamp_ns, self.clock_msg.clock)
            self.clock_pub.publish(self.clock_msg)
        if not resend:
            self.publish_visuals()

    def setup_robot_topics(self, ns: str) -> None:
        """The robot for RViz / Foxglove / robot_state_publisher's users: its URDF on robot_description (latched),
        every joint's state, TF world -> odom (identity: the sim's odometry does not drift) and base_link's
        fixed joints on /tf_static, odom -> base_link and every moving link from MuJoCo's ground truth on /tf,
        and the geoms as markers in `world`. Frames carry frame_prefix; the URDF's names do not (as
        robot_state_publisher's frame_prefix; RViz's RobotModel display takes it as its TF Prefix)."""
        frame = lambda name: self.frame_prefix + name
        self.robot = robot_model.for_env(self.env)
        self.description_pub = self.create_publisher(String, graph.topic(ns, "robot_description"), graph.LATCHED)
        self.description_pub.publish(String(data=self.robot.urdf()))
        self.joint_states = JointStateEncoder(self.robot.model)
        self.joint_state_msg = JointState(name=self.joint_states.names)
        self.joint_state_msg.header.frame_id = frame(robot_model.BASE_LINK)
        self.joint_state_pub = self.create_publisher(JointState, graph.topic(ns, "joint_states"), 10)
        fixed = [j for j in self.robot.joints if j.kind == "fixed"]
        self.moving = [j for j in self.robot.joints if j.kind != "fixed"]
        static = [graph.transform(frame(graph.WORLD_FRAME), frame(graph.ODOM_FRAME))]  # stamp 0: valid at all times
        static += [graph.transform(frame(j.parent), frame(j.child), j.xyz, j.quat) for j in fixed]
        self.tf_static_pub = self.create_publisher(TFMessage, "/tf_static", graph.TF_STATIC)  # global, as tf2's
        self.tf_static_pub.publish(TFMessage(transforms=static))
        self.tf_msg = TFMessage(transforms=[graph.transform(frame(graph.ODOM_FRAME), frame(robot_model.BASE_LINK))]
                                + [graph.transform(frame(j.parent), frame(j.child)) for j in self.moving])
        self.tf_pub = self.create_publisher(TFMessage, "/tf", graph.TF)
        self.scene = scene.for_env(self.env)
        world = frame(graph.WORLD_FRAME)
        self.markers_msg = MarkerArray(markers=[graph.marker(k, shape, world) for k, shape in enumerate(self.scene.shapes)])
        self.markers_pub = self.create_publisher(MarkerArray, graph.topic(ns, "markers"), 10)
        self.markers_at = -np.inf

    def publish_visuals(self) -> None:
        """joint_states and TF at every step, stamped with its sim time; the markers at most markers_hz."""
        data = self.robot.data
        js = self.joint_state_msg
        graph.ns_to_stamp(self.stamp_ns, js.header.stamp)
        js.position, js.velocity, js.effort = (to_float64_field(v) for v in self.joint_states.encode(data))
        self.joint_state_pub.publish(js)
        link_pos, link_quat = self.robot.link_poses(data)
        rel_pos, rel_quat = self.robot.joint_transforms(data, self.moving)
        for t, xyz, q in zip(self.tf_msg.transforms, [link_pos[0], *rel_pos], [link_quat[0], *rel_quat]):
            graph.ns_to_stamp(self.stamp_ns, t.header.stamp)
            graph.set_transform(t, xyz, q)
        self.tf_pub.publish(self.tf_msg)
        now = time.monotonic()
        if self.markers_hz and now - self.markers_at < 1.0 / self.markers_hz:
            return
        self.markers_at = now
        positions, quaternions = self.scene.poses()
        for m, pos, q in zip(self.markers_msg.markers, positions, quaternions):
            graph.ns_to_stamp(self.stamp_ns, m.header.stamp)
            m.pose.position.x, m.pose.position.y, m.pose.position.z = pos.tolist()
            m.pose.orientation.w, m.pose.orientation.x, m.pose.orientation.y, m.pose.orientation.z = q.tolist()
        self.markers_pub.publish(self.markers_msg)

    def step(self, actions: np.ndarray) -> None:
        # the omega the team acts with on this step: lockstep zeroes any agent acting with another than the owner's;
        # realtime applies the agents' latest answers (their omega, when they agree)
        keys = set(self.last_keys)
        agreed = keys.pop() if len(keys) == 1 and None not in keys else None
        acting = self.preference_key if self.mode == "lockstep" or agreed is None else agreed
        if not self.ep_segments or self.ep_segments[-1][1] != acting:
            self.ep_segments.append([self.ep_steps, acting])  # an omega switch inside the episode, shown as such
        self.applied = actions.copy()  # what a held command repeats
        _, reward, term, trunc = self.env.step_arrays(actions)
        # the reward belongs to the step just taken: stamped with that step's sim time
        graph.ns_to_stamp(self.stamp_ns, self.reward_msg.header.stamp)
        self.total_steps += 1
        self.ep_steps += 1
        self.ep_return += reward
        self.reward_msg.values = to_float64_field(reward)
        if term or trunc:
            self.reward_pub.publish(self.reward_msg)
            self.finish_episode(term)
        else:
            # the agents' next observations first: the reward and the bookkeeping below overlap their forward pass
            self.publish_observations()
            self.reward_pub.publish(self.reward_msg)

    # --- callbacks ---
    def on_action(self, i: int, msg: AgentAction) -> None:
        torques = validate_action(msg.control, msg.name, self.spec.agents[i])  # MomaError: refused (Inputs)
        if msg.sim_run != self.run_id:  # an answer to another (dead) sim process's observation
            self.counters[i].count("stale_actions")
            return
        key = tuple(msg.preference)  # float32 values as Python floats: preference_key of the agent's omega
        self.last_keys[i] = key
        if self.mode == "realtime":
            self.on_realtime_answer(i, graph.stamp_to_ns(msg.header.stamp), torques)
            return
        if graph.stamp_to_ns(msg.header.stamp) != self.stamp_ns:
            self.counters[i].count("stale_actions")
            return
        self.answered_once[i] = True
        if self.answers[i] is None:
            self.agent_round_trips[i].append(time.monotonic() - self.published_at)
        self.answers[i] = (key, torques)
        if all(a is not None for a in self.answers):
            self.try_step_lockstep(timed_out=False)

    def try_step_lockstep(self, timed_out: bool) -> None:
        if self.paused or self.estopped:
            return
        behind = [i for i, a in enumerate(self.answers) if a is not None and a[0] != self.preference_key]
        if behind and not timed_out:
            # an agent acts with another omega (the new one has not reached it yet): ask the same step again,
            # so that all agents switch on the same step, for up to action_timeout
            if self.disagree_since is None:
                self.disagree_since = time.monotonic()
            if time.monotonic() - self.disagree_since < self.action_timeout:
                self.sim_counters.count("preference_resyncs")
                self.publish_observations(resend=True)
                return
        if not timed_out:
            self.round_trips.append(time.monotonic() - self.published_at)
        actions = np.zeros((self.spec.n_agents, self.spec.act_dim))
        for i, a in enumerate(self.answers):
            if a is None:
                self.counters[i].count("deadline_misses")
                self.ep_misses[i] += 1
                self.apply_safe(i, actions, "no answer within action_timeout")
            elif i in behind:  # never run the team with mixed omegas: this agent gets the safe action
                self.counters[i].count("preference_disagreements")
                self.apply_safe(i, actions, f"acts with omega {[round(x, 6) for x in a[0]]}, not {self.preference}")
            else:
                self.safe_since[i] = None
                actions[i, : len(a[1])] = a[1]
        self.step(actions)

    def lockstep_tick(self) -> None:
        self.apply_pending_preference()
        if not self.answers or all(a is not None for a in self.answers):
            return
        waited = time.monotonic() - self.published_at
        if not all(self.answered_once):
            if waited > RESEND_S:  # start-up (paused or not): agents still joining; nothing is stepped without them
                self.publish_observations(resend=True)
            return
        if not self.paused and not self.estopped and waited > self.action_timeout:
            self.try_step_lockstep(timed_out=True)

    def on_realtime_answer(self, i: int, stamp: int, torques) -> None:
        """Held for the next tick (the newest answer); late (past its tick) or stale answers are counted."""
        n = deadline.observation_of(stamp, self.spec.control_dt)
        verdict = deadline.Deadlines.STALE if n is None else self.deadlines.answer(i, n, next_tick=self.total_steps)
        if verdict == deadline.Deadlines.STALE:  # older than the answer held, or no observation's stamp
            self.counters[i].count("stale_actions")
            return
        self.actions[i] = 0.0
        self.actions[i, : len(torques)] = torques
        if verdict == deadline.Deadlines.LATE:
            self.counters[i].count("late_answers")
        elif n == self.total_steps:  # an answer to the newest observation: its round trip
            self.agent_round_trips[i].append(time.monotonic() - self.published_at)

    def realtime_tick(self) -> None:
        """Tick k = the step from observation k: each agent's answer; for an agent that misses, its last command
        held (hold_periods in a row at most), then the safe action. Nothing steps until every agent answered."""
        self.apply_pending_preference()
        if self.paused or self.estopped:
            return
        if self.waiting_for_agents:  # start-up, or an e-stop released: never a step on commands nobody gave
            if not self.deadlines.all_answered(self.total_steps):
                if time.monotonic() - self.published_at > RESEND_S:
                    self.publish_observations(resend=True)
                return
            self.waiting_for_agents = False
        missed = self.deadlines.tick(self.total_steps)
        commands = self.deadlines.commands()
        actions = self.actions.copy()
        for i in np.flatnonzero(missed):
            self.counters[i].count("deadline_misses")
            self.ep_misses[i] += 1
            if commands[i] == deadline.Deadlines.HOLD:
                actions[i] = self.applied[i]
            else:
                self.apply_safe(i, actions, f"{self.deadlines.misses_in_a_row[i]} missed ticks in a row")
        for i in np.flatnonzero(~missed):
            self.safe_since[i] = None
        self.step(actions)

    def apply_safe(self, i: int, actions: np.ndarray, why: str) -> None:
        """Agent i's joints get the safe action this step (engaged, counted and logged once when it begins)."""
        qpos, qvel = self.env.raw_state()
        if self.safe_since[i] is None:
            self.safe_since[i] = self.total_steps
            self.safe[i].engage(qpos)
            self.counters[i].count("safe_stops")
            self.get_logger().error(f"agent_{i}: {why}: safe action ({self.safe[i].kind}) from step "
                                    f"{self.total_steps}", throttle_duration_sec=1.0)
        actions[i] = 0.0
        actions[i, : self.spec.agents[i].act_dim] = self.safe[i](qpos, qvel)

    # --- omega: one owner ---
    def check_parameters(self, params) -> SetParametersResult:
        try:
            return self._check_parameters(params)
        except Exception as e:  # noqa: BLE001 - a parameter set is external input too: refused, never fatal
            self.inputs.refuse("parameters", "rejected_parameters", e)
            return SetParametersResult(successful=False, reason=f"refused: {type(e).__name__}: {e}")

    def _check_parameters(self, params) -> SetParametersResult:
        for prm in params:
            if prm.name == "use_sim_time" and prm.value:
                return SetParametersResult(successful=False, reason="the sim is the source of /clock: no use_sim_time")
            if prm.name == "policy_bundle" and prm.value:
                reason = "" if prm.value.startswith("/") else \
                    f"policy_bundle {prm.value!r}: give an absolute path (every agent resolves it on its own host)"
                reason = reason or self.check_bundle(prm.value)
                if reason:
                    self.sim_counters.count("rejected_bundles")
                    return SetParametersResult(successful=False, reason=reason)
            if prm.name == "preference":
                try:
                    validate(prm.value, self.spec.n_objectives)
                except (MomaError, TypeError, ValueError) as e:
                    self.sim_counters.count("rejected_preferences")
                    reason = str(e) if isinstance(e, MomaError) else f"preference {prm.value!r}: {e}"
                    self.publish_verdict(prm.value or [], False, reason)
                    return SetParametersResult(successful=False, reason=reason)
        return SetParametersResult(successful=True)

    def apply_parameters(self, params) -> None:
        try:
            self._apply_parameters(params)
        except Exception as e:  # noqa: BLE001
            self.inputs.refuse("parameters", "rejected_parameters", e)

    def _apply_parameters(self, params) -> None:
        for prm in params:
            if prm.name == "preference":
                self.apply_preference(prm.value)
            elif prm.name == "paused":
                self.apply_pause(bool(prm.value))
            elif prm.name == "policy_bundle" and prm.value and prm.value != self.announced_bundle:
                self.announced_bundle = prm.value
                self.bundle_pub.publish(String(data=prm.value))
                self.get_logger().info(f"policy bundle now {prm.value!r}")

    def check_bundle(self, path: str) -> str:
        """Why `path` cannot be this task's active bundle ('' if it can): every agent's file verified."""
        try:
            for i in range(self.spec.n_agents):
                bundles.load_agent(path, i, task_id=self.task)
        except MomaError as e:
            return f"bundle {path!r}: {e}"
        except Exception as e:  # noqa: BLE001 - whatever a path or file provokes (an OSError: name too long)
            return f"bundle {path[:200]!r}: {type(e).__name__}: {str(e)[:200]}"
        return ""

    def on_bundle_announced(self, msg: String) -> None:
        """An announcement by another node: the parameter follows it (the agents verify it themselves)."""
        if not msg.data or msg.data == self.get_parameter("policy_bundle").value:
            return  # its own announcement, or nothing new
        previous, self.announced_bundle = self.announced_bundle, msg.data  # apply_parameters: do not re-announce
        result = self.set_parameters([Parameter("policy_bundle", Parameter.Type.STRING, msg.data)])[0]
        if result.successful:
            self.bundle_pub.publish(String(data=msg.data))  # kept latched here, for agents that join later
        else:
            self.announced_bundle = previous
            self.get_logger().warn(f"{result.reason}; the policy_bundle parameter keeps "
                                   f"{self.get_parameter('policy_bundle').value!r}")

    def apply_preference(self, values) -> None:
        """Publish the validated omega latched for the agents (as given: moma_ac.deploy.omega's rule never
        normalises); remember the omega their answers must carry; publish the verdict."""
        omega = validate(values, self.spec.n_objectives).astype(np.float32)
        self.active_pub.publish(Float32MultiArray(data=omega.tolist()))
        self.preference_key = preference_key(omega)  # the agents check the same float32 values and act with them
        self.preference = [round(x, 6) for x in self.preference_key]
        self.publish_verdict(values, True, "")
        if self.preference != getattr(self, "logged_preference", None):  # a flood of changes: one line a second
            self.logged_preference = self.preference
            self.get_logger().info(f"preference now {self.preference}", throttle_duration_sec=1.0)

    def publish_verdict(self, values, accepted: bool, reason: str) -> None:
        """preference_verdict: this request accepted, or refused with its reason; the omega in force after it."""
        source, rid = self.request
        active = getattr(self, "preference_key", ())
        self.verdict_pub.publish(graph.verdict(values, accepted, reason, active, source, rid))

    def on_preference(self, msg: Float32MultiArray) -> None:
        """Refused at once if invalid; else kept as the newest request, applied at the next control tick (a flood
        costs one parameter set per tick, not one per message); the request it replaces is superseded."""
        values = [float(x) for x in msg.data]
        rid = graph.request_id(msg)
        if rid and rid in self.request_ids:  # sent again before its verdict reached the sender: judged already
            self.sim_counters.count("repeated_requests")
            return
        if rid:
            self.request_ids.append(rid)
        try:
            validate(values, self.spec.n_objectives)
        except (MomaError, TypeError, ValueError) as e:
            self.sim_counters.count("rejected_preferences")
            self.topic_verdict(values, rid, False, str(e) if isinstance(e, MomaError) else f"preference {values!r}: {e}")
            self.get_logger().warn(f"{e}; rejected, keeping {self.preference}", throttle_duration_sec=1.0)
            return
        if self.pending_preference is not None:
            old_values, old_rid = self.pending_preference
            self.sim_counters.count("superseded_preferences")
            if old_rid:  # nobody waits for the verdict of a request without an id (ros2 topic pub): none sent
                self.topic_verdict(old_values, old_rid, False, f"superseded by {rid or 'a request without id'}")
        self.pending_preference = (values, rid)

    def topic_verdict(self, values, rid: str, accepted: bool, reason: str) -> None:
        self.request = ("topic", rid)
        try:
            self.publish_verdict(values, accepted, reason)
        finally:
            self.request = ("parameter", "")

    def apply_pending_preference(self) -> None:
        """The newest request on `preference`, if any: set as the parameter (checked and applied there)."""
        if self.pending_preference is None:
            return
        (values, rid), self.pending_preference = self.pending_preference, None
        self.request = ("topic", rid)  # echoed in the verdict (moma-pref waits for its id)
        try:
            result = self.set_parameters([Parameter("preference", Parameter.Type.DOUBLE_ARRAY, values)])[0]
        finally:
            self.request = ("parameter", "")  # what a later set by the parameter service is
        if not result.successful:
            self.get_logger().warn(f"{result.reason}; rejected, keeping {self.preference}", throttle_duration_sec=1.0)

    def on_reset(self, request, response):
        self.finish_episode(False, reason="reset service")
        response.success, response.message = True, f"episode {self.episode} started"
        return response

    def on_pause(self, request, response):
        self.set_parameters([Parameter("paused", Parameter.Type.BOOL, bool(request.data))])  # -> apply_pause
        response.success, response.message = True, "paused" if self.paused else "running"
        return response

    def on_estop(self, request, response):
        """true: stop stepping at once, latched (pause cannot undo it); false: release. After a release nothing
        steps until every agent answered the current observation (asked again)."""
        engage = bool(request.data)
        was, self.estopped = self.estopped, engage
        if engage and not was:
            self.sim_counters.count("estops")
            self.get_logger().error(f"ESTOP at step {self.total_steps}: not stepping until released (~/estop false)")
        elif was and not engage:
            self.waiting_for_agents = True
            self.get_logger().warn(f"ESTOP released at step {self.total_steps}: stepping once every agent answered")
            self.publish_observations(resend=True)
        response.success = True
        response.message = f"ESTOP latched at step {self.total_steps}" if self.estopped else \
            f"released at step {self.total_steps}"
        return response

    def apply_pause(self, paused: bool) -> None:
        was, self.paused = self.paused, paused
        if was and not paused and self.mode == "lockstep":
            # the current step asked again: fresh answers (an answer given while paused may carry an omega
            # changed since, and a monitor that joined during the pause sees the step answered)
            self.publish_observations(resend=True)
        self.get_logger().info("paused" if paused else "running")

    def publish_diagnostics(self) -> None:
        """Levels from the last WINDOW_S seconds: ERROR for an agent acting with another omega or missing
        MISSES_ERROR deadlines, WARN for fewer misses or rejected messages, OK once they stop."""
        for c in (self.sim_counters, *self.counters):
            c.tick()
        self.rate_samples.append((time.monotonic(), self.total_steps))
        (t0, s0), (t1, s1) = self.rate_samples[0], self.rate_samples[-1]
        self.step_rate = (s1 - s0) / (t1 - t0) if t1 > t0 else 0.0
        extra = {"steps": self.total_steps, "episodes": self.episode, "step_rate": round(self.step_rate, 1),
                 "mode": self.mode, "paused": self.paused, "estop": self.estopped,
                 "action_timeout_s": round(self.action_timeout, 6), "control_qos": self.control_qos,
                 "hold_periods": self.deadlines.hold_periods, "safe_action": self.safe[0].kind}
        if self.mode == "realtime":
            extra["deadline_periods"] = self.deadlines.periods
        extra.update(round_trip_ms(self.round_trips))
        extra["preference"] = self.preference
        waiting = [i for i, a in enumerate(self.answered_once if self.mode == "lockstep" else
                                           self.deadlines.answered >= self.total_steps) if not a] \
            if self.mode == "lockstep" or self.waiting_for_agents else []
        extra["waiting_for_agents"] = waiting
        if self.estopped:
            statuses = [self.sim_counters.status(extra, level=ERROR, message=f"ESTOP latched at step "
                                                 f"{self.total_steps}: not stepping (release: ~/estop false)")]
        elif waiting:
            statuses = [self.sim_counters.status(extra, level=WARN, message=f"waiting for agent(s) {waiting} to "
                                                 "answer: not stepping")]
        else:
            statuses = [self.sim_counters.status(extra)]
        for i, c in enumerate(self.counters):
            misses, disagreements = c.recent("deadline_misses"), c.recent("preference_disagreements")
            level = message = None
            if disagreements:
                level, message = ERROR, (f"acts with another omega than {self.preference}: zero torque on "
                                         f"{disagreements} step(s) in the last {WINDOW_S} s")
            elif self.safe_since[i] is not None:
                level, message = ERROR, f"safe action ({self.safe[i].kind}) since step {self.safe_since[i]}"
            elif misses:
                level = ERROR if misses >= MISSES_ERROR else WARN
                message = f"{misses} deadline miss(es) (held, then the safe action) in the last {WINDOW_S} s"
            statuses.append(c.status(round_trip_ms(self.agent_round_trips[i]), level=level, message=message))
        self.diag_pub.publish(diagnostic_array(self, statuses))


def round_trip_ms(seconds) -> dict:
    """p50/p99 in ms of the last round trips ({} before the first)."""
    if not seconds:
        return {}
    p50, p99 = np.percentile(np.array(seconds) * 1e3, [50, 99])
    return {"round_trip_p50_ms": round(float(p50), 3), "round_trip_p99_ms": round(float(p99), 3)}


def main(args=None) -> int:
    return run_node(SimNode, args)


if __name__ == "__main__":
    raise SystemExit(main())
