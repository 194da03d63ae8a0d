"""trainer_node: runs a moma_ac training job, exports a bundle at each evaluation (or at the end) and
announces it on policy_bundle so running policy nodes hot-swap to it.

Exit codes: 0 = trained to the end; 1 = training failed; 2 = bad configuration (one line); 130 / 143 = stopped by
SIGINT / SIGTERM, after finishing the episode and writing the checkpoint (`-p resume:=true` continues it)."""
from __future__ import annotations

import functools
import json
import sys
import threading
import time
from pathlib import Path

import rclpy
from rclpy.duration import Duration
from rclpy.exceptions import ParameterException
from rclpy.node import Node
from rclpy.signals import SignalHandlerOptions
from diagnostic_msgs.msg import DiagnosticArray
from std_msgs.msg import String

from moma_ac.deploy import bundle as bundles
from moma_ac import METRIC_NAMES as NAMES, RunConfig, Trainer, make_config, summary_line
from moma_ac.util import stop
from moma_ac.util.errors import MomaError, one_line_warnings
from moma_common import graph, weights
from moma_interfaces.msg import PolicyWeights
from moma_common.diagnostics import Counters, diagnostic_array
from moma_common.parameters import declare
from moma_common.spin import StartupError, check_parameters, exit_on_help


class TrainerNode(Node):
    def __init__(self):
        super().__init__("trainer", namespace=graph.DEFAULT_NAMESPACE)
        p = functools.partial(declare, self)  # all read-only: the run's configuration is fixed at start-up
        run = dict(task=p("task", "HalfCheetah-2x3", "task id"), algo=p("algo", "moma-td3", "algorithm"),
                   steps=p("steps", 500_000, "environment steps", low=1), out=p("out", "runs/trainer", "run directory"),
                   seed=p("seed", 0, "seed", low=0),
                   eval_every_episodes=p("eval_every_episodes", 100, "evaluate (and export) every N episodes", low=1),
                   eval_weights=p("eval_weights", 100, "coverage-set omegas per evaluation", low=1),
                   eval_episodes=p("eval_episodes", 5, "episodes per omega", low=1),
                   max_episode_steps=p("max_episode_steps", 1000, "episode length", low=1))
        learning_starts = p("learning_starts", 25_000, "random-action steps before updates", low=0)
        self.export_mode = p("export", "each_eval", "each_eval or end")
        self.linger_s = p("announce_linger_s", 3.0, "seconds the latched bundle stays up after training", low=0.0)
        send_weights = p("send_weights", False, "also send each agent its exported weights over the graph "
                         "(agent_<i>/policy_weights), for policy nodes on hosts without this run directory")
        ns = graph.RELATIVE
        if self.export_mode not in ("each_eval", "end"):
            raise StartupError(f"export must be 'each_eval' or 'end', got {self.export_mode!r}")
        try:
            self.trainer = Trainer(RunConfig(**run), make_config(run["algo"], learning_starts=learning_starts),
                                   resume=p("resume", False, "resume from the run's checkpoint"), progress=False, on_eval=self.on_eval)
        except MomaError as e:
            raise StartupError(str(e)) from None
        self.bundle_pub = self.create_publisher(String, graph.bundle_topic(ns), graph.LATCHED)
        self.weights_pubs = [self.create_publisher(PolicyWeights, graph.weights_topic(ns, i), graph.LATCHED)
                             for i in range(self.trainer.spec.n_agents)] if send_weights else []
        self.progress_pub = self.create_publisher(String, graph.topic(ns, "training_progress"), 10)
        self.diag_pub = self.create_publisher(DiagnosticArray, "/diagnostics", 10)
        self.counters = Counters(graph.status_name(self))
        self.last_summary: dict = {}
        self.stopped = threading.Event()
        # training runs in the main thread: a small thread reports on /diagnostics once a second meanwhile
        threading.Thread(target=self.report_loop, daemon=True).start()

    def report_loop(self) -> None:
        while not self.stopped.wait(1.0):
            self.report()

    def report(self) -> None:
        now, step = time.monotonic(), self.trainer.state["step"]
        t0, step0 = getattr(self, "_last_report", (now, step))
        self._last_report = (now, step)
        self.counters.tick()
        extra = {"step": step, "steps_total": self.trainer.run.steps,
                 "env_steps_per_s": round((step - step0) / max(now - t0, 1e-9), 1),
                 **{k: self.last_summary[k] for k in self.last_summary if k in NAMES}}
        done = "finished" if step >= self.trainer.run.steps else "training"
        self.diag_pub.publish(diagnostic_array(self, [self.counters.status(
            extra, message=f"{done} {self.trainer.run.algo} on {self.trainer.run.task}: step {step}")]))

    def export(self, row: dict) -> Path:
        t = self.trainer
        out = Path(t.run.out) / "bundles" / f"step_{row['step']:08d}"
        metrics = {k: row[k] for k in (*NAMES, "step")}
        bundles.export(t.algo.actor, t.spec, out, algorithm=t.run.algo, steps=row["step"], seed=t.run.seed,
                       config=t.algo_config.to_dict(), metrics=metrics, front=row["front"])
        return out.resolve()

    def on_eval(self, row: dict) -> None:
        summary = {k: row[k] for k in ("step", "episode", *NAMES, "wall_s")}
        self.last_summary = summary
        self.progress_pub.publish(String(data=json.dumps(summary)))
        final = row["step"] >= self.trainer.run.steps
        if self.export_mode == "each_eval" or final:
            path = self.export(row)
            self.bundle_pub.publish(String(data=str(path)))
            for pub, msg in zip(self.weights_pubs, weights.messages(path)):  # latched, each on its agent's topic
                pub.publish(msg)
            self.get_logger().info(f"step {row['step']}: {summary_line(row)}; announced {path}")



def main(args=None) -> int:
    """Training runs in the main thread: this node only publishes (DDS serves late joiners of the
    latched policy_bundle by itself), so it needs no executor.

    SIGINT and SIGTERM alike: the episode ends, the checkpoint is written (moma_ac's GracefulStop, while
    training), then the node exits 130 / 143 (128 + the signal). rclpy's own handlers stay off: they shut the
    context down at once, and the training went on publishing into it (RCLError: publisher's context is invalid)."""
    exit_on_help(sys.modules[__name__], args)
    rclpy.init(args=args, signal_handler_options=SignalHandlerOptions.NO)
    stop.install()  # until training starts, and after it: a signal raises Interrupted at once
    one_line_warnings("trainer")  # a resume's notes (moma_ac.core.checkpoint), one line each
    node = None
    try:
        node = TrainerNode()
        check_parameters(node)
        node.trainer.train()
        node.stopped.set()
        # transient_local lives only as long as its writer: stay a moment so that nodes still being
        # discovered get the final bundle, then make sure every matched one acknowledged it; meanwhile the
        # final status is repeated (/diagnostics is volatile: a monitor matched late still gets it)
        deadline = time.monotonic() + node.linger_s
        node.report()
        while time.monotonic() < deadline:
            time.sleep(min(0.5, max(0.0, deadline - time.monotonic())))
            node.report()
        node.bundle_pub.wait_for_all_acked(Duration(seconds=5.0))
        return 0
    except (StartupError, ParameterException) as e:
        print(f"[ERROR] {e}", file=sys.stderr)
        return 2
    except MomaError as e:
        print(f"[ERROR] training failed: {e}", file=sys.stderr)
        return 1
    except KeyboardInterrupt as e:
        e = stop.as_interrupted(e)
        print(f"[INFO] interrupted by {stop.signal_name(e.signum)}{' ' + str(e) if str(e) else ''}", file=sys.stderr)
        return e.exit_code
    finally:
        if node is not None:
            node.stopped.set()
            node.destroy_node()
        rclpy.try_shutdown()


if __name__ == "__main__":
    raise SystemExit(main())
