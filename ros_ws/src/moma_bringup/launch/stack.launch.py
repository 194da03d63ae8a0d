"""ros2 launch moma_bringup stack.launch.py bundle:=/path/to/bundle [task:=...] [mode:=...] [preference:='[0.8, 0.2]']
[namespace:=/moma] [frame_prefix:=robot2/] [publish_clock:=false]

For a full ROS 2 Jazzy install; the same nodes as `moma-stack up` (moma_bringup.nodes.stack_nodes, with
moma_bringup.defaults). The whole graph shuts down when the sim exits (its episodes done, or a crash). The policy
nodes autostart (configure + activate at start-up); for a managed bring-up start them with autostart:=false and
drive them with a lifecycle manager (nav2_lifecycle_manager, `ros2 lifecycle set`), as moma-stack does."""
from launch import LaunchDescription
from launch.actions import DeclareLaunchArgument, EmitEvent, OpaqueFunction, RegisterEventHandler
from launch.event_handlers import OnProcessExit
from launch.events import Shutdown
from launch.substitutions import LaunchConfiguration
from launch_ros.actions import Node

from moma_ac.deploy import bundle as bundles
from moma_bringup import defaults
from moma_bringup.nodes import stack_nodes
from moma_common import graph


def _nodes(context):
    cfg = {k: LaunchConfiguration(k).perform(context)
           for k in (*defaults.SIM, "bundle", "namespace", "preference", "frame_prefix", "publish_clock")}
    omega = [float(x) for x in cfg["preference"].strip("[] ").replace(",", " ").split()] if cfg["preference"] else None
    sim = {k: type(v)(cfg[k]) for k, v in defaults.SIM.items()}
    if cfg["frame_prefix"] != "auto":  # auto: the sim derives it from the namespace (robot2/ in /robot2)
        sim["frame_prefix"] = cfg["frame_prefix"]
    if cfg["publish_clock"].lower() not in ("true", "1"):  # one /clock per domain: every other stack says false
        sim["publish_clock"] = False
    specs = stack_nodes(cfg["bundle"], cfg["task"], cfg["namespace"], sim=sim,
                        agents=range(len(bundles.read_manifest(cfg["bundle"])["agents"])),
                        agent_params={"control_qos": graph.control_reliability(cfg["mode"], cfg["control_qos"])},
                        preference=omega, managed=False)  # no lifecycle manager here: the agents autostart
    nodes = [Node(package=s.package, executable=s.executable, name=s.name, namespace=s.namespace, output="screen",
                  parameters=[s.parameters]) for s in specs]
    stop_with_sim = RegisterEventHandler(OnProcessExit(target_action=nodes[0], on_exit=[EmitEvent(event=Shutdown(
        reason="the sim exited"))]))
    return [*nodes, stop_with_sim]


def generate_launch_description():
    args = [DeclareLaunchArgument(k, default_value=str(v)) for k, v in defaults.SIM.items()]
    args += [DeclareLaunchArgument("bundle"), DeclareLaunchArgument("namespace", default_value=defaults.NAMESPACE),
             DeclareLaunchArgument("preference", default_value="", description="initial omega, e.g. '[0.8, 0.2]'"),
             DeclareLaunchArgument("frame_prefix", default_value="auto", description="TF frame prefix (auto: from "
                                   "the namespace)"),
             DeclareLaunchArgument("publish_clock", default_value="true", description="false for every stack but one "
                                   "on a domain")]
    return LaunchDescription([*args, OpaqueFunction(function=_nodes)])
