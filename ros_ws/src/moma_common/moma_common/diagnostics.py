"""Counters published on /diagnostics: every rejected message is counted under a reason."""
from __future__ import annotations

import socket
from collections import Counter

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue


class Counters:
    def __init__(self, name: str, hardware_id: str | None = None):
        # hardware_id: the host, so that a distributed stack's statuses say which machine they come from
        self.name, self.hardware_id, self.counts = name, hardware_id or socket.gethostname(), Counter()

    def count(self, key: str, n: int = 1) -> None:
        self.counts[key] += n

    def status(self, extra: dict | None = None, message: str = "ok") -> DiagnosticStatus:
        values = {**{k: v for k, v in sorted(self.counts.items())}, **(extra or {})}
        level = DiagnosticStatus.WARN if any(k.startswith("rejected") and v for k, v in self.counts.items()) \
            else DiagnosticStatus.OK
        return DiagnosticStatus(level=level, name=self.name, message=message, hardware_id=self.hardware_id,
                                values=[KeyValue(key=str(k), value=str(v)) for k, v in values.items()])


def diagnostic_array(node, statuses) -> DiagnosticArray:
    msg = DiagnosticArray(status=list(statuses))
    msg.header.stamp = node.get_clock().now().to_msg()
    return msg
