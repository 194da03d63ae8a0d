"""launch/stack.launch.py starts the graph `moma-stack up` starts. ROS 2's `launch` and `launch_ros` are not on
PyPI (docs/ros.md, *Building*), so the launch file runs here against stand-ins for them that record what it
asks for: its Node(...) actions are compared with moma-stack's command lines for the same arguments."""
import runpy
import sys
import types

import yaml

from conftest import REPO
from moma_bringup import defaults, stack

LAUNCH_FILE = REPO / "ros_ws" / "src" / "moma_bringup" / "launch" / "stack.launch.py"


class Action:
    """Any launch entity: keeps what it was constructed with."""

    def __init__(self, *args, **kwargs):
        self.args, self.kwargs = args, kwargs


class LaunchConfiguration(Action):
    def perform(self, context):
        return context[self.args[0]]


def stub_launch(monkeypatch):
    names = {"launch": ["LaunchDescription"],
             "launch.actions": ["DeclareLaunchArgument", "EmitEvent", "OpaqueFunction", "RegisterEventHandler"],
             "launch.event_handlers": ["OnProcessExit"], "launch.events": ["Shutdown"],
             "launch.substitutions": [], "launch_ros": [], "launch_ros.actions": ["Node"]}
    for module, classes in names.items():
        mod = types.ModuleType(module)
        for cls in classes:
            setattr(mod, cls, type(cls, (Action,), {}))
        monkeypatch.setitem(sys.modules, module, mod)
    sys.modules["launch.substitutions"].LaunchConfiguration = LaunchConfiguration


def launched_nodes(monkeypatch, **launch_args) -> list[dict]:
    """Node(...) keyword arguments of `ros2 launch moma_bringup stack.launch.py k:=v ...`, in order."""
    stub_launch(monkeypatch)
    description = runpy.run_path(str(LAUNCH_FILE))["generate_launch_description"]()
    entities = description.args[0]
    context = {a.args[0]: a.kwargs.get("default_value") for a in entities if type(a).__name__ == "DeclareLaunchArgument"}
    context.update(launch_args)
    assert None not in context.values(), context  # every argument without a default is given
    (opaque,) = [a for a in entities if type(a).__name__ == "OpaqueFunction"]
    actions = opaque.kwargs["function"](context)
    (handler,) = [a for a in actions if type(a).__name__ == "RegisterEventHandler"]
    nodes = [a for a in actions if type(a).__name__ == "Node"]
    assert handler.args[0].kwargs["target_action"] is nodes[0]  # the graph stops with the sim
    return [a.kwargs for a in nodes]


def stack_nodes(monkeypatch, argv) -> list[dict]:
    """moma-stack's nodes for `moma-stack up ARGV`, read back from its command lines, as launch_ros's Node()."""
    seen = []
    monkeypatch.setattr(stack, "up", lambda args: seen.append(args) or 0)
    assert stack.main(["up", *argv]) == 0
    (args,) = seen
    out = []
    for label, cmd in stack.commands(args, 2, args.task or "HalfCheetah-2x3"):
        assert cmd[:2] == [sys.executable, "-m"] and cmd[3] == "--ros-args", cmd
        package, executable = cmd[2].split(".")
        node = {"package": package, "executable": executable, "parameters": {}}
        for flag, value in zip(cmd[4::2], cmd[5::2]):
            key, _, text = value.partition(":=")
            if flag == "-r":
                node[{"__node": "name", "__ns": "namespace"}[key]] = text
            else:  # rcl reads a -p value as YAML
                node["parameters"][key] = yaml.safe_load(text)
        out.append(node)
    return out


def test_launch_file_starts_the_nodes_moma_stack_starts(monkeypatch):
    monkeypatch.chdir(REPO)  # a relative bundle path, as a user in the repository gives it
    launched = launched_nodes(monkeypatch, bundle="bundles/HalfCheetah-2x3", mode="realtime", seed="7",
                              namespace="/robot2", preference="[0.8, 0.2]")
    started = stack_nodes(monkeypatch, ["bundles/HalfCheetah-2x3", "--mode", "realtime", "--seed", "7",
                                        "--namespace", "/robot2", "--omega", "0.8", "0.2"])
    assert [n["name"] for n in launched] == ["sim", "agent_0_policy", "agent_1_policy"]
    assert len(launched) == len(started)
    for launch_node, stack_node in zip(launched, started):
        assert launch_node.pop("output") == "screen"
        (params,) = launch_node.pop("parameters")
        stack_params = stack_node.pop("parameters")
        assert launch_node == stack_node  # package, executable, name, namespace
        if stack_node["name"] == "sim":
            # moma-stack passes the flags given (a params file may set the rest), the launch file every argument,
            # whose defaults are the sim's own
            assert params == {**defaults.SIM, **stack_params}, (params, stack_params)
            assert params["preference"] == [0.8, 0.2] and params["mode"] == "realtime" and params["seed"] == 7
        else:
            # moma-stack drives its agents' lifecycle; the launch file's configure and activate themselves
            assert stack_params.pop("autostart") is False and "autostart" not in params
            assert params == stack_params, (params, stack_params)
            assert params["bundle"] == str(REPO / "bundles" / "HalfCheetah-2x3")


def test_launch_file_passes_frame_prefix_and_publish_clock_as_moma_stack_does(monkeypatch):
    """A second stack on one domain: its own TF prefix and no /clock, from either launcher (issue 39 item 2)."""
    monkeypatch.chdir(REPO)
    launched = launched_nodes(monkeypatch, bundle="bundles/HalfCheetah-2x3", namespace="/robot2", frame_prefix="r2/",
                              publish_clock="false")
    started = stack_nodes(monkeypatch, ["bundles/HalfCheetah-2x3", "--namespace", "/robot2", "--frame-prefix", "r2/",
                                        "--no-clock"])
    (sim,) = [n for n in launched if n["name"] == "sim"]
    (stack_sim,) = [n for n in started if n["name"] == "sim"]
    assert sim["parameters"][0]["frame_prefix"] == stack_sim["parameters"]["frame_prefix"] == "r2/"
    assert sim["parameters"][0]["publish_clock"] is stack_sim["parameters"]["publish_clock"] is False
    default = launched_nodes(monkeypatch, bundle="bundles/HalfCheetah-2x3", namespace="/robot2")[0]["parameters"][0]
    assert "frame_prefix" not in default and "publish_clock" not in default  # the sim's own defaults
