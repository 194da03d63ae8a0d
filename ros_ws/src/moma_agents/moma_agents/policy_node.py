"""policy_node: one agent's decentralised actor head, conditioned on the preference omega.

Sees only its own observation topic, the active preference (from its owner, the sim) and its own bundle file (manifest.json +
agent_<i>.safetensors). Answers each observation (moma_interfaces/AgentObservation) with an AgentAction: the
observation's stamp and sim_run, the omega it acted with (`preference`) and the normalised control.

A managed (lifecycle) node, the ROS 2 convention for deployable nodes: configure = load and verify the bundle
and subscribe (omega, swaps and weights are followed from then on); activate = answer observations; deactivate =
stop answering (the sim applies its missing-answer rule); cleanup = drop the policy and its topics; shutdown =
exit. `autostart` (default true) configures and activates at start-up, so `python -m moma_agents.policy_node`
runs as a plain node; `moma-stack` starts its agents with autostart false and drives the transitions.
"""
from __future__ import annotations

import functools
import time
from array import array
from pathlib import Path

import numpy as np
from diagnostic_msgs.msg import DiagnosticArray
from rclpy.clock import Clock, ClockType
from rclpy.lifecycle import LifecycleNode, LifecycleState, TransitionCallbackReturn
from rclpy.task import Future
from std_msgs.msg import Float32MultiArray, Float64MultiArray, String

from moma_interfaces.msg import AgentAction, AgentObservation, PolicyWeights

from moma_ac.deploy import bundle as bundles
from moma_ac.util.errors import MomaError
from moma_ac.deploy.joint_state import ObservationDecoder, to_float64_field
from moma_ac.deploy.omega import check_region, check_region_bounds, validate
from moma_common import graph
from moma_common.diagnostics import ERROR, STALE, WARN, Counters, diagnostic_array
from moma_common.inputs import Inputs
from moma_common.parameters import declare
from moma_common.spin import StartupError, run_node


def compatible(new: bundles.AgentPolicy, old: bundles.AgentPolicy) -> str:
    """Why `new` cannot replace `old` on a running node ('' if it can)."""
    if new.manifest["task_id"] != old.manifest["task_id"]:
        return f"bundle is for task {new.manifest['task_id']!r}, this node runs {old.manifest['task_id']!r}"
    if new.spec != old.spec:
        return "observation spec or actuated joints differ"
    if new.omega_dim != old.omega_dim:
        return f"omega dimension {new.omega_dim} != {old.omega_dim}"
    return ""


class PolicyNode(LifecycleNode):
    def __init__(self):
        # /moma/agent_<i>_policy when started by moma-stack (-r __node:=agent_<i>_policy); -r __ns:= moves it
        super().__init__("policy", namespace=graph.DEFAULT_NAMESPACE)
        p = functools.partial(declare, self)
        self.path = p("bundle", "", "path of the policy bundle loaded by configure (hot swaps: the policy_bundle "
                      "and agent_<i>/policy_weights topics)")
        self.index = p("agent", -1, "this node's agent index in the bundle", low=-1)
        self.initial = list(p("initial_preference", [0.0], "omega until the first active_preference arrives "
                              "([0.0] = uniform)"))
        self.task = p("task", "", "optional: refuse a bundle trained for another task")
        self.command_topic = p("command_topic", "", "also publish ros2_control's convention: "
                               "std_msgs/Float64MultiArray of command_gains x control on this topic, e.g. "
                               "agent_0_effort_controller/commands ('' = off)")
        self.gains = list(p("command_gains", [1.0], "per actuated joint (or one for all): the factor from "
                            "normalised control to the controller's command, e.g. the MuJoCo gear for N.m", ))
        self.backend = p("backend", "numpy", "per-message forward pass: numpy (AgentPolicy.step) or onnxruntime "
                         "(the bundle's agent_<i>.onnx, written by moma-export --onnx)")
        self.omega_min = list(p("omega_min", [0.0], "refuse an omega with any omega_i below this (1 value = every "
                                "objective; e.g. the trained range)"))
        self.omega_max = list(p("omega_max", [1.0], "refuse an omega with any omega_i above this (1 or d values)"))
        self.weights_cache = p("weights_cache", "", "directory where weights received over the graph are kept (a "
                               "one-agent bundle); configure loads them instead of `bundle` ('' = off)")
        self.max_weights_mb = p("max_weights_mb", 64.0, "refuse a policy_weights message larger than this "
                                "(its file and manifest; an agent's file is well under 1 MB)", low=0.001, high=1e4)
        self.max_weights_per_s = p("max_weights_per_s", 2.0, "policy_weights messages verified per second at most "
                                   "(a burst of 2); the others are dropped unread and counted (dropped_weights), so "
                                   "that a flood of weights cannot starve the answers", low=0.01, high=1e4)
        self.weights_budget = (time.monotonic(), 2.0)  # (last refill, tokens): a token bucket of max_weights_per_s
        self.stale_periods = p("stale_periods", 40, "/diagnostics says STALE after this many control periods "
                               "without an observation", low=1)
        self.control_qos = p("control_qos", "", "observations and answers: best_effort (depth 1) or reliable, as the "
                             "sim's control_qos; '' = match a sim of either kind (observations read best effort, "
                             "answers sent reliable: a best-effort reader matches a reliable writer and vice versa)")
        autostart = p("autostart", True, "configure and activate at start-up (false: wait for the lifecycle "
                      "transitions, e.g. from moma-stack or `ros2 lifecycle set`)")
        self.counters = Counters(graph.status_name(self))
        self.inputs = Inputs(self, self.counters)  # every external input: refused and counted, never fatal
        self.done = Future()  # completed by the shutdown transition: the process exits
        self.policy = None  # set by configure
        self.answering = False  # active
        self.configure_error = ""
        self.topics = []  # what configure created and cleanup destroys
        self.diag_pub = self.create_publisher(DiagnosticArray, "/diagnostics", 10)
        self.create_timer(1.0, self.publish_diagnostics, clock=Clock(clock_type=ClockType.STEADY_TIME))
        self._rclpy_change_state = self._service_change_state.callback
        self._service_change_state.callback = self.on_change_state
        self.starting = autostart  # a failed configure then exits 2 with one line (run_node's), not two
        if autostart:
            if self.trigger_configure() != TransitionCallbackReturn.SUCCESS:
                raise StartupError(self.configure_error)
            self.trigger_activate()
        self.starting = False

    @property
    def state(self) -> str:
        return self._state_machine.current_state[1]

    def on_change_state(self, request, response):
        """rclpy's own ~/change_state handler raises on a transition the current state does not have (e.g.
        activate while unconfigured), which kills the node (rclpy 7.1): refuse it, count it, keep running."""
        t = request.transition
        have = self._state_machine.available_transitions
        if not any((t.label and t.label == label) or (not t.label and t.id == tid) for tid, label, *_ in have):
            self.counters.count("rejected_transitions")
            self.get_logger().warn(f"transition {t.label or t.id} refused: not available in state {self.state} "
                                   f"(available: {', '.join(label for _, label, *_ in have)})")
            response.success = False
            return response
        return self._rclpy_change_state(request, response)

    def on_configure(self, state: LifecycleState) -> TransitionCallbackReturn:
        try:
            self._load()
        except MomaError as e:
            self.configure_error = f"agent {self.index}: {e}"
            self.counters.count("failed_configures")
            if not self.starting:
                self.get_logger().error(f"configure failed: {self.configure_error}")
            return TransitionCallbackReturn.FAILURE
        self.configure_error = ""
        self._create_topics()
        self.get_logger().info(f"agent {self.index} ({', '.join(self.policy.spec.actuated_joints)}) from "
                               f"{self.bundle_path}, omega {self.omega.round(4).tolist()}: configured")
        return TransitionCallbackReturn.SUCCESS

    def on_activate(self, state: LifecycleState) -> TransitionCallbackReturn:
        self.answering = True
        self.get_logger().info("active: answering observations")
        return super().on_activate(state)  # enables the lifecycle publishers

    def on_deactivate(self, state: LifecycleState) -> TransitionCallbackReturn:
        self.answering = False
        self.get_logger().info("inactive: not answering (the sim applies its missing-answer rule)")
        return super().on_deactivate(state)

    def on_cleanup(self, state: LifecycleState) -> TransitionCallbackReturn:
        self._destroy_topics()
        self.get_logger().info("cleaned up: unconfigured")
        return TransitionCallbackReturn.SUCCESS

    def on_shutdown(self, state: LifecycleState) -> TransitionCallbackReturn:
        self.answering = False
        self._destroy_topics()
        self.get_logger().info("shut down: exiting")
        if not self.done.done():
            self.done.set_result(0)
        return TransitionCallbackReturn.SUCCESS

    def _load(self) -> None:
        """Read and verify everything configure needs (parameters, bundle, cache, omega); raises MomaError."""
        if not self.path:
            raise MomaError("parameter 'bundle' (path of a policy bundle) is required")
        if self.index < 0:
            raise MomaError("parameter 'agent' (this node's agent index) is required")
        if self.control_qos not in ("", *graph.CONTROL_QOS):
            raise MomaError(f"control_qos must be {' or '.join(graph.CONTROL_QOS)} or '', got {self.control_qos!r}")
        if self.backend not in ("numpy", "onnxruntime"):
            raise MomaError(f"backend must be 'numpy' or 'onnxruntime', got {self.backend!r}")
        policy = bundles.load_agent(self.path, self.index, task_id=self.task or None)
        path, policy = self._cached(self.path, policy)
        d = policy.omega_dim
        omega = validate(self.initial, d) if self.initial != [0.0] else np.full(d, 1.0 / d)
        check_region_bounds(self.omega_min, self.omega_max, d)
        check_region(omega, self.omega_min, self.omega_max)
        n_act = policy.spec.act_dim
        if self.command_topic and (len(self.gains) not in (1, n_act) or not all(np.isfinite(self.gains))):
            raise MomaError(f"command_gains: {len(self.gains)} values; give 1 or {n_act} finite values")
        step_fn = self._step_fn(path, policy)
        self.omega, self.bundle_path = omega, path
        self.stale_after_s = self.stale_periods * float(policy.manifest["control_dt"])
        self.last_observation = None  # steady time of the latest observation
        self.last_stamp, self.sim_run = -1, ""  # the sim process's run id of the latest observation
        self._set_policy(policy, step_fn)
        self.command_gains = np.broadcast_to(np.asarray(self.gains, dtype=np.float64), (n_act,)).copy()

    def _create_topics(self) -> None:
        ns = graph.RELATIVE
        # only the newest observation matters (depth 1); answers keep LOCKSTEP's history for readers that fall
        # behind (a recorder) unless best effort is asked for
        observations = graph.control_profile(self.control_qos or "best_effort", 1)
        answers = graph.control_profile("best_effort", 1) if self.control_qos == "best_effort" else graph.LOCKSTEP
        self.pub = self.create_lifecycle_publisher(AgentAction, graph.action_topic(ns, self.index), answers)
        self.command_pub = None
        if self.command_topic:
            self.command_msg = Float64MultiArray()
            self.command_pub = self.create_lifecycle_publisher(Float64MultiArray, self.command_topic, graph.LOCKSTEP)
        sub = self.inputs.subscription
        self.topics = [
            sub(AgentObservation, graph.observation_topic(ns, self.index), self.on_observation, observations,
                "rejected_observations", name="observation"),
            # omega comes from its owner (the sim), latched: a node started mid-run acts with the current omega
            sub(Float32MultiArray, graph.active_preference_topic(ns), self.on_preference, graph.LATCHED,
                "rejected_preferences", name="active_preference"),
            sub(String, graph.bundle_topic(ns), self.on_bundle, graph.LATCHED, "rejected_bundles",
                name="policy_bundle"),
            # this agent's own weights, for hosts that do not share the bundle's files (no other agent's reach it)
            sub(PolicyWeights, graph.weights_topic(ns, self.index), self.on_weights, graph.LATCHED,
                "rejected_weights", name="policy_weights")]

    def _destroy_topics(self) -> None:
        for sub in self.topics:
            self.destroy_subscription(sub)
        for pub in (getattr(self, "pub", None), getattr(self, "command_pub", None)):
            if pub is not None:
                self.destroy_lifecycle_publisher(pub)
        self.topics, self.pub, self.command_pub, self.policy, self.active = [], None, None, None, None

    def _step_fn(self, path, policy: bundles.AgentPolicy):
        """(padded clipped observation, omega) -> action, by the configured backend."""
        if self.backend == "numpy":
            return policy.step
        from moma_ac.deploy.onnx_agent import OnnxAgent
        entry = policy.manifest["agents"][self.index].get("onnx")
        if entry is None:
            raise MomaError(f"bundle {str(path)!r} has no ONNX files (moma-export --onnx)")
        onnx, n = OnnxAgent(f"{path}/{entry['file']}", entry["sha256"]), policy.spec.obs_dim
        # the graph clips and pads by itself; omega was checked when it arrived (set_omega), as for AgentPolicy.step
        return lambda obs, omega: onnx.run(obs[None, :n], omega[None])[0]

    def _set_policy(self, policy: bundles.AgentPolicy, step_fn) -> None:
        # one assignment swaps everything the observation callback uses: atomic between two steps. The
        # answer message is built once and refilled (publish serialises synchronously), names set once
        answer = AgentAction(name=list(policy.spec.actuated_joints))
        self.active = (policy, ObservationDecoder(policy.spec, policy.input_obs_dim), answer, step_fn)
        self.policy = policy

    def on_observation(self, msg: AgentObservation) -> None:
        self.last_observation = time.monotonic()
        if not self.answering:  # configured, not active
            self.counters.count("unanswered_inactive")
            return
        stamp = graph.stamp_to_ns(msg.header.stamp)
        # another sim process (restarted): its stamps start again, so a dead one's late message cannot block it;
        # else older than the last answered step: out of order, unless it is stamp 0, the first step of a
        # (re)started sim, which the sim re-sends until answered
        if msg.sim_run == self.sim_run and stamp < self.last_stamp and stamp != 0:
            self.counters.count("rejected_stale_observations")
            return
        out = self.active[2]  # the answer message of the policy act() uses (one callback: no swap in between)
        control = self.act(msg)  # MomaError (or anything a malformed message raises): refused by Inputs
        self.sim_run, self.last_stamp = msg.sim_run, stamp  # only an observation it could use moves them
        out.header.stamp = msg.header.stamp
        out.sim_run = msg.sim_run
        out.preference = self.omega_field
        out.control = to_float64_field(control)
        self.pub.publish(out)
        if self.command_pub is not None:  # ros2_control's forward command controllers: data only, joint order
            self.command_msg.data = to_float64_field(self.command_gains * control)
            self.command_pub.publish(self.command_msg)

    def act(self, msg: AgentObservation) -> np.ndarray:
        """The node's step: an observation message -> the normalised control it answers with, by moma_ac.deploy's
        rules: ObservationDecoder (the manifest's observation clip, taskspec.clip_bounds; zero padding), then the
        backend's forward pass with the omega set_omega accepted. MomaError for a message it cannot use."""
        _, decoder, _, step = self.active
        return step(decoder.decode(msg.name, msg.position, msg.velocity), self.omega_f32)

    @property
    def omega(self) -> np.ndarray:
        return self._omega

    @omega.setter
    def omega(self, value: np.ndarray) -> None:
        self._omega = value
        self.omega_f32 = value.astype(np.float32)
        self.omega_field = array("f", self.omega_f32.tobytes())  # what AgentAction.preference stores without a check per element

    def on_preference(self, msg: Float32MultiArray) -> None:
        try:
            self.set_omega(msg.data)
        except MomaError as e:
            raise MomaError(f"{e}; keeping {self.omega.round(4).tolist()}") from None
        self.get_logger().info(f"preference now {self.omega.round(4).tolist()}")

    def set_omega(self, values) -> None:
        """Act with omega `values` from the next observation on: moma_ac.deploy.omega's rule (d finite values >= 0
        summing to 1, never normalised; the same MomaError as AgentPolicy.__call__), then this node's region."""
        omega = validate(values, self.policy.omega_dim)
        check_region(omega, self.omega_min, self.omega_max)
        self.omega = omega

    def on_bundle(self, msg: String) -> None:
        if msg.data == self.bundle_path:  # the bundle it runs, announced again (the sim keeps it latched)
            return
        try:
            new = bundles.load_agent(msg.data, self.index)  # load and verify fully before switching
            reason = compatible(new, self.policy)
            new_step = self._step_fn(msg.data, new) if not reason else None
        except MomaError as e:
            reason = str(e)
        if reason:
            raise MomaError(f"bundle {msg.data!r} refused: {reason}; keeping {self.bundle_path!r}")
        self._switch(new, new_step, msg.data, "bundle_swaps")

    def _switch(self, new: bundles.AgentPolicy, step_fn, label: str, counter: str) -> None:
        """The one hot-swap path (a bundle path or weights over the graph): atomic, counted, logged."""
        self._set_policy(new, step_fn)
        self.bundle_path = label
        self.counters.count(counter)
        self.get_logger().info(f"switched to {label!r}")

    def _cached(self, path: str, policy: bundles.AgentPolicy) -> tuple[str, bundles.AgentPolicy]:
        """The weights_cache's bundle when it holds a verified, compatible one for this agent (a restart
        resumes the latest weights received over the graph), else the start-up bundle."""
        if not self.weights_cache or not (Path(self.weights_cache) / bundles.MANIFEST).is_file():
            return path, policy
        try:
            cached = bundles.load_agent(self.weights_cache, self.index)
            reason = compatible(cached, policy)
        except MomaError as e:
            reason = str(e)
        if reason:
            self.get_logger().warn(f"weights_cache {self.weights_cache!r} not used: {reason}")
            return path, policy
        self.get_logger().info(f"resuming the weights received last, from {self.weights_cache!r}")
        return self.weights_cache, cached

    def on_weights(self, msg: PolicyWeights) -> None:
        """Weights over the graph: everything a bundle's files are checked for, then one atomic switch."""
        if not self.take_weights_token():  # before any copy or hash; refused (rejected_weights), and counted apart
            self.counters.count("dropped_weights")
            raise MomaError(f"more than max_weights_per_s ({self.max_weights_per_s:g}) policy_weights messages: "
                            "dropped unread")
        source = msg.source or "?"
        size_mb = (len(msg.safetensors) + len(msg.manifest_json)) / 2**20
        try:
            if size_mb > self.max_weights_mb:  # checked before any copy, hash or parse
                raise MomaError(f"{size_mb:.1f} MB is more than max_weights_mb ({self.max_weights_mb:g})")
            data = bytes(msg.safetensors)
            if msg.agent != self.index:
                raise MomaError(f"weights for agent {msg.agent} on agent {self.index}'s topic")
            m = bundles.parse_manifest(msg.manifest_json, f"policy_weights from {source!r}")
            if msg.sha256 != bundles.agent_entry(m, self.index).get("sha256"):
                raise MomaError("the message's sha256 differs from its manifest's")
            if msg.sha256 == self.policy.manifest["agents"][self.index].get("sha256"):
                return  # the weights it runs, delivered again (latched, or a re-announcement)
            new = bundles.agent_from_bytes(m, self.index, data, f"agent_{self.index} weights from {source!r}")
            reason = compatible(new, self.policy)
            if not reason and self.backend != "numpy":
                reason = "the onnxruntime backend loads a bundle's ONNX files: weights over the graph need backend numpy"
        except MomaError as e:
            reason = str(e)
        if reason:
            raise MomaError(f"policy weights from {source!r} refused: {reason}; keeping {self.bundle_path!r}")
        self._switch(new, new.step, f"weights {msg.sha256[:12]} from {source}", "weights_swaps")
        if self.weights_cache:
            self._write_cache(m, data)

    def take_weights_token(self) -> bool:
        """True if one more policy_weights message may be verified now (max_weights_per_s, bursts of 2)."""
        now = time.monotonic()
        last, tokens = self.weights_budget
        tokens = min(2.0, tokens + (now - last) * self.max_weights_per_s)
        self.weights_budget = (now, tokens - 1.0 if tokens >= 1.0 else tokens)
        return tokens >= 1.0

    def _write_cache(self, manifest: dict, data: bytes) -> None:
        """The received weights as a one-agent bundle: weights first, the manifest last (each atomic), so a
        reader never sees a manifest without its file."""
        import json

        from moma_ac.util.io import atomic_write_bytes, atomic_write_text
        try:
            cache = Path(self.weights_cache)
            cache.mkdir(parents=True, exist_ok=True)
            atomic_write_bytes(cache / manifest["agents"][self.index]["weights"], data)
            atomic_write_text(cache / bundles.MANIFEST, json.dumps(manifest, indent=1))
        except OSError as e:
            self.get_logger().error(f"weights_cache {self.weights_cache!r}: {e}")

    def publish_diagnostics(self) -> None:
        """ERROR while configure failed; WARN while unconfigured or inactive (lifecycle); STALE while active and
        no observation arrived for stale_periods control periods (sim paused, gone, or not reaching this
        host); else WARN for messages rejected in the last diagnostics.WINDOW_S s; else OK."""
        self.counters.tick()
        extra = {"lifecycle": self.state}
        level = message = None
        if self.policy is None:
            level, message = (ERROR, f"configure failed: {self.configure_error}") if self.configure_error else \
                (WARN, f"{self.state}: no policy loaded")
        else:
            extra |= {"bundle": self.bundle_path, "omega": self.omega.round(6).tolist(), "last_stamp_ns": self.last_stamp}
            silent = time.monotonic() - self.last_observation if self.last_observation is not None else None
            if not self.answering:
                level, message = WARN, f"{self.state}: not answering"
            elif silent is None or silent > self.stale_after_s:
                level = STALE
                message = "no observation yet" if silent is None else f"no observation for {silent:.1f} s"
        self.diag_pub.publish(diagnostic_array(self, [self.counters.status(extra, level, message)]))


def main(args=None) -> int:
    return run_node(PolicyNode, args)


if __name__ == "__main__":
    raise SystemExit(main())
