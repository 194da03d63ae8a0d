"""The stack's node list: one source for `moma-stack up` (stack.py) and launch/stack.launch.py, so both start
the same graph (which nodes; their package, executable, name, namespace and parameters)."""
from __future__ import annotations

import os
from collections.abc import Iterable, Sequence
from dataclasses import dataclass

from moma_common import graph


@dataclass(frozen=True)
class NodeSpec:
    label: str  # the launcher's name for it ("sim", "agent_<i>"): log prefixes and exit codes
    package: str
    executable: str  # the console script (`ros2 run package executable`)
    name: str
    namespace: str
    parameters: dict

    @property
    def module(self) -> str:
        """`python -m` target: every node's console script is its package's module of the same name."""
        return f"{self.package}.{self.executable}"


def stack_nodes(bundle: str, task: str, namespace: str, *, sim: dict | None, agents: Iterable[int],
                agent_params: dict | None = None, preference: Sequence[float] | None = None,
                managed: bool = True) -> list[NodeSpec]:
    """The sim (unless `sim` is None: the parameters it gets besides task and omega) and one policy node per
    agent index in `agents` (each with the bundle, its index, the task and `agent_params`). `preference`: the
    initial omega of the sim (its owner) and of every agent, so their first answers carry it. `managed`: the caller
    drives the agents' lifecycle (moma-stack: configure all, then activate all), else each configures and
    activates itself at start-up (a launch file without a lifecycle manager)."""
    omega = [float(x) for x in preference] if preference else None
    out = []
    if sim is not None:
        params = {"task": task, **sim, **({"preference": omega} if omega else {})}
        out.append(NodeSpec("sim", "moma_sim", "sim_node", graph.SIM_NODE, namespace, params))
    for i in agents:
        params = {"bundle": os.path.abspath(bundle), "agent": i, "task": task, **(agent_params or {})}
        if managed:  # else the node's default: it configures and activates itself
            params["autostart"] = False
        if omega:
            params["initial_preference"] = omega
        out.append(NodeSpec(f"agent_{i}", "moma_agents", "policy_node", graph.policy_node_name(i), namespace, params))
    return out
