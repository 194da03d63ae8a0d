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


def help_requested(args=None) -> bool:
    """-h / --help among the node's own arguments (those before --ros-args)."""
    argv = list(sys.argv[1:] if args is None else args[1:] if args and not str(args[0]).startswith("-") else args)
    own = argv[: argv.index("--ros-args")] if "--ros-args" in argv else argv
    return "-h" in own or "--help" in own


def _value(node, module, text: bool) -> str:
    """A parameter's default (repr) or description (text) as the source gives it: evaluated where it is a
    module-level expression (an f-string over testbed.TASKS, say), else the source itself."""
    import ast

    try:
        value = node.value if isinstance(node, ast.Constant) else \
            eval(compile(ast.Expression(node), "<parameter>", "eval"), dict(vars(module)))  # noqa: S307
    except Exception:  # refers to something only __init__ has
        return ast.unparse(node)
    return value if text and isinstance(value, str) else repr(value)


def node_usage(module) -> str:
    """A node's --help: its docstring, how ROS 2 passes it parameters, and every parameter it declares with
    moma_common.parameters.declare (read from its source: nothing is started, no rclpy)."""
    import ast
    import inspect
    import textwrap

    name = getattr(getattr(module, "__spec__", None), "name", None) or module.__name__
    params = []
    for call in ast.walk(ast.parse(inspect.getsource(module))):
        if not isinstance(call, ast.Call) or getattr(call.func, "id", None) not in ("p", "declare"):
            continue
        a = call.args[1:] if call.func.id == "declare" else call.args
        if len(a) >= 3 and isinstance(a[0], ast.Constant) and isinstance(a[0].value, str):
            params.append((a[0].value, _value(a[1], module, False), _value(a[2], module, True)))
    lines = [f"usage: python -m {name} [-h] [--ros-args [-p NAME:=VALUE]... [--params-file YAML] "
             "[-r __node:=NAME] [-r __ns:=NAMESPACE]]", "", (module.__doc__ or "").strip(), "",
             "parameters (-p NAME:=VALUE; `ros2 param describe` shows them on the running node):"]
    for pname, default, desc in params:
        lines += textwrap.wrap(f"{pname} (default {default}): {desc}", width=110, initial_indent="  ",
                               subsequent_indent="      ")
    return "\n".join(lines)


def exit_on_help(module, args=None) -> None:
    """--help: print the node's usage and exit 0, before anything starts."""
    if help_requested(args):
        print(node_usage(module))
        raise SystemExit(0)


def run_node(node_factory, args=None) -> int:
    from rclpy.experimental import EventsExecutor  # lean executor: several times the default's message rate

    exit_on_help(sys.modules[node_factory.__module__], args)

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
