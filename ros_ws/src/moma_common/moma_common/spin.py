"""`run_node`: the one main() body of every MOMA node (EventsExecutor, clean shutdown, exit codes)."""
from __future__ import annotations

import signal
import sys
import time

import rclpy
from rclpy.exceptions import ParameterException
from rclpy.executors import ExternalShutdownException
from rclpy.signals import SignalHandlerOptions

STOP_SIGNALS = (signal.SIGINT, signal.SIGTERM)
LINGER_S = 0.5  # spinning on after a node's `done` completes, so its last replies and messages go out


class StartupError(Exception):
    """Bad configuration found at start-up: logged as one line, exit code 2."""


def check_parameters(node) -> None:
    """Refuse parameters given on the command line that the node never declared (typos stay silent otherwise)."""
    unknown = sorted(set(node._parameter_overrides) - set(node._parameters))
    if unknown:
        raise StartupError(f"{node.get_name()}: unknown parameter(s) {', '.join(unknown)}; "
                           f"declared: {', '.join(sorted(node._parameters))}")


def run_node(node_factory, args=None) -> int:
    from rclpy.experimental import EventsExecutor  # lean executor: several times the default's message rate

    # Ctrl-C / SIGTERM only set a flag that the loop below checks between callbacks. rclpy's own handlers shut
    # the context down at once, from wherever the signal lands: a callback then publishing on the dead context
    # raised, and a lockstep sim stopped with Ctrl-C exited 1 with a FATAL traceback (4 of 6 tries)
    rclpy.init(args=args, signal_handler_options=SignalHandlerOptions.NO)
    stop = []
    for sig in STOP_SIGNALS:
        signal.signal(sig, lambda signum, frame: stop.append(signum))
    code, node = 0, None
    try:
        node = node_factory()
        check_parameters(node)
        executor = EventsExecutor()
        executor.add_node(node)
        done = getattr(node, "done", None)  # an rclpy Future a node completes with its exit code
        # spin_once with a timeout, not spin_until_future_complete(done): in this rclpy the latter
        # blocks without a timeout and never runs timers (seen with EventsExecutor, rclpy 7.1.6)
        while not stop and rclpy.ok() and not (done is not None and done.done()):
            executor.spin_once(timeout_sec=0.1)
        if done is not None and done.done():
            code = int(done.result() or 0)
            # rmw_fastrtps publishes asynchronously: the reply to the request that completed `done` (a lifecycle
            # shutdown) may still be queued, and exiting at once lost it under load (the caller timed out once)
            linger = time.monotonic() + LINGER_S
            while not stop and time.monotonic() < linger:
                executor.spin_once(timeout_sec=0.05)
    except (StartupError, ParameterException) as e:  # wrong parameter types land here too
        print(f"[ERROR] {e}", file=sys.stderr)
        code = 2
    except (KeyboardInterrupt, ExternalShutdownException):
        code = 0
    finally:
        if node is not None:
            node.destroy_node()
        if rclpy.ok():
            rclpy.try_shutdown()
    return code
