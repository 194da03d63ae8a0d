"""Counters published on /diagnostics: every rejected message is counted under a reason. The values are
lifetime counts (for dashboards); the level comes from what happened in the last WINDOW_S seconds, so a
status goes back to OK once a fault stops (see `Counters.recent`)."""
from __future__ import annotations

import socket
from collections import Counter, deque

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue

WINDOW_S = 5  # diagnostics are published once a second: the level looks at the last 5 publications
OK, WARN, ERROR, STALE = (DiagnosticStatus.OK, DiagnosticStatus.WARN, DiagnosticStatus.ERROR,
                          DiagnosticStatus.STALE)


class Counters:
    def __init__(self, name: str, hardware_id: str | None = None, window: int = WINDOW_S):
        # hardware_id: the host, so that a distributed stack's statuses say which machine they come from
        self.name, self.hardware_id, self.counts = name, hardware_id or socket.gethostname(), Counter()
        self.snapshots: deque[dict] = deque([{}], maxlen=window + 1)  # {}: events before the first tick count

    def count(self, key: str, n: int = 1) -> None:
        self.counts[key] += n

    def tick(self) -> None:
        """Called once per diagnostics publication, before `recent` and `status`."""
        self.snapshots.append(dict(self.counts))

    def recent(self, key: str) -> int:
        """How many `key` events in the last `window` publications."""
        return self.counts[key] - (self.snapshots[0].get(key, 0) if self.snapshots else 0)

    def recent_rejections(self) -> int:
        return sum(self.recent(k) for k in self.counts if k.startswith("rejected"))

    def status(self, extra: dict | None = None, level: int | None = None, message: str | None = None) -> DiagnosticStatus:
        """level/message default to WARN 'rejected messages ...' when messages were refused recently, else OK."""
        values = {**{k: v for k, v in sorted(self.counts.items())}, **(extra or {})}
        if level is None:
            rejected = self.recent_rejections()
            level, message = (WARN, f"{rejected} message(s) rejected in the last {len(self.snapshots) - 1} s") \
                if rejected else (OK, message or "ok")
        return DiagnosticStatus(level=bytes([level]) if isinstance(level, int) else level, name=self.name,
                                message=message or "ok", hardware_id=self.hardware_id,
                                values=[KeyValue(key=str(k), value=str(v)) for k, v in values.items()])


def diagnostic_array(node, statuses) -> DiagnosticArray:
    msg = DiagnosticArray(status=list(statuses))
    msg.header.stamp = node.get_clock().now().to_msg()
    return msg
