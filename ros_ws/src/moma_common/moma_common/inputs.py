"""`Inputs`: the one door of a node's external input (subscriptions, services, parameter callbacks).

No message, path or file ends a node: a callback that raises (MomaError for a refusal it names, or anything a
stranger's bytes provoke: AttributeError, TypeError, KeyError, ...) has its message refused, counted under the
input's counter (a `rejected_*` key on /diagnostics), logged at a bounded rate per input (a burst of LOG_BURST
lines, then one a second, saying how many were refused since the last line), and the node keeps running. Every message that reaches a callback is counted
(`received_<input>`), so a monitor compares what arrived with what was refused.

`admit` is where each incoming message is accepted before its callback runs: the place for message authentication
(issue 37 item 1) to check a tag and raise to refuse.
"""
from __future__ import annotations

import time

from moma_ac.util.errors import MomaError


class Inputs:
    LOG_BURST = 5  # refusal lines an input may log at once; then one a second (a token bucket per input)

    def __init__(self, node, counters, lines_per_s: float = 1.0):
        self.node, self.counters, self.lines_per_s = node, counters, lines_per_s
        self._logged: dict[str, tuple[float, float, int]] = {}  # input -> (time, tokens, refusals not logged)

    def admit(self, name: str, msg) -> None:
        """Accept `msg` on input `name` or raise (refused). Every message passes here first."""

    def guard(self, name: str, callback, counter: str, counters=None):
        """`callback(msg)` behind the door: counted as received, refused on any exception."""
        counters = counters or self.counters

        def guarded(msg):
            counters.count(f"received_{name}")
            try:
                self.admit(name, msg)
                callback(msg)
            except Exception as e:  # noqa: BLE001 - anything a stranger's message raises: refused, never fatal
                self.refuse(name, counter, e, counters)
        return guarded

    def subscription(self, kind, topic: str, callback, qos, counter: str, name: str | None = None, counters=None):
        name = name or topic.strip("/").replace("/", "_")
        return self.node.create_subscription(kind, topic, self.guard(name, callback, counter, counters), qos)

    def service(self, kind, service: str, callback, counter: str = "rejected_requests"):
        """A service whose handler never ends the node: on an exception the request is refused (success false
        and the reason, where the response has those fields) and counted."""
        name = service.strip("~/").replace("/", "_")

        def guarded(request, response):
            self.counters.count(f"received_{name}")
            try:
                self.admit(name, request)
                return callback(request, response)
            except Exception as e:  # noqa: BLE001
                self.refuse(name, counter, e)
                for field, value in (("success", False), ("successful", False), ("message", f"refused: {e}")):
                    if hasattr(response, field):
                        setattr(response, field, value)
                return response
        return self.node.create_service(kind, service, guarded)

    def refuse(self, name: str, counter: str, error, counters=None) -> None:
        """Count one refusal of input `name` under `counter`; log it unless this input's lines are over the rate."""
        (counters or self.counters).count(counter)
        now = time.monotonic()
        last, tokens, since = self._logged.get(name, (now, float(self.LOG_BURST), 0))
        tokens = min(float(self.LOG_BURST), tokens + (now - last) * self.lines_per_s)
        if tokens < 1.0:
            self._logged[name] = (now, tokens, since + 1)
            return
        self._logged[name] = (now, tokens - 1.0, 0)
        more = f" (and {since} more refused since the last line)" if since else ""
        what = str(error) if isinstance(error, (str, MomaError)) else f"{type(error).__name__}: {error}"
        what = what if len(what) <= 300 else what[:300] + "..."  # a stranger's 100 kB path is not logged whole
        self.node.get_logger().warn(f"{name}: refused: {what}{more}")
