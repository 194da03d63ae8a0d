"""`Driver`: moma-stack's lifecycle manager for the policy nodes it starts (as nav2's lifecycle_manager does):
configure every agent, then activate every agent; on stop, shut them down. Uses only the standard
lifecycle_msgs services, so `ros2 lifecycle set` or any other manager drives the same nodes."""
from __future__ import annotations

import time

import rclpy
from lifecycle_msgs.msg import Transition
from lifecycle_msgs.srv import ChangeState, GetState
from rclpy.executors import SingleThreadedExecutor
from rclpy.signals import SignalHandlerOptions

GOAL = {"configure": "inactive", "activate": "active", "deactivate": "inactive", "cleanup": "unconfigured",
        "shutdown": "finalized"}


class Driver:
    def __init__(self, node_names: list[str], namespace: str):
        self.ctx = rclpy.Context()
        # no rclpy signal handlers: the launcher's own stop the nodes cleanly (stack.STOP_SIGNALS)
        rclpy.init(context=self.ctx, signal_handler_options=SignalHandlerOptions.NO)
        self.node = rclpy.create_node("stack", namespace=namespace, context=self.ctx)
        self.executor = SingleThreadedExecutor(context=self.ctx)
        self.executor.add_node(self.node)
        self.clients = {n: (self.node.create_client(GetState, f"{n}/get_state"),
                            self.node.create_client(ChangeState, f"{n}/change_state")) for n in node_names}

    def _wait(self, waiting, timeout: float, alive=lambda: True) -> None:
        """Spin while waiting() holds, up to `timeout` s, and while alive()."""
        deadline = time.monotonic() + timeout
        while waiting() and time.monotonic() < deadline and alive():
            self.executor.spin_once(timeout_sec=0.05)

    def state(self, name: str, timeout: float = 3.0) -> str | None:
        get, _ = self.clients[name]
        fut = get.call_async(GetState.Request())
        self._wait(lambda: not fut.done(), timeout)
        if not fut.done():
            get.remove_pending_request(fut)
            return None
        return fut.result().current_state.label

    def wait_for_services(self, timeout: float, alive=lambda: True) -> list[str]:
        """Nodes whose lifecycle services did not answer a get_state within `timeout` (a first call right after
        discovery can lose its response in Fast DDS: asked again until answered)."""
        deadline = time.monotonic() + timeout
        missing = list(self.clients)
        while missing and time.monotonic() < deadline and alive():
            missing = [n for n in missing if self.state(n, timeout=1.0) is None]
        return missing

    def transition(self, names: list[str], label: str, timeout: float = 30.0, alive=lambda: True,
                   exited=lambda name: False) -> list[str]:
        """Ask every node in `names` for the transition at once; returns the nodes that did not reach its goal
        state. A change_state whose answer was lost is judged by the node's state afterwards. `exited(name)`:
        the node's process is gone, which after `shutdown` is the goal reached: neither waited for nor asked
        (a node that exits right after answering can lose the answer, and a dead node answers nothing)."""
        futs = {n: self.clients[n][1].call_async(ChangeState.Request(transition=Transition(label=label)))
                for n in names}
        self._wait(lambda: any(not f.done() and not exited(n) for n, f in futs.items()), timeout, alive)
        failed = []
        for n, f in futs.items():
            if f.done() and f.result().success:
                continue
            if not f.done():
                self.clients[n][1].remove_pending_request(f)
            if exited(n):
                if label != "shutdown":
                    failed.append(n)
            elif self.state(n) != GOAL[label]:
                failed.append(n)
        return failed

    def close(self) -> None:
        self.node.destroy_node()
        self.ctx.try_shutdown()
