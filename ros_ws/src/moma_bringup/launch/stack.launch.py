"""ros2 launch moma_bringup stack.launch.py bundle:=/path/to/bundle [task:=...] [mode:=...] [preference:='[0.8, 0.2]']
[namespace:=/moma]

For a full ROS 2 Jazzy install; same defaults and node names as `moma-stack up` (moma_bringup.defaults,
moma_common.graph). The whole graph shuts down when the sim exits (its episodes done, or a crash). The policy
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
from moma_common import graph


def _nodes(context):
    cfg = {k: LaunchConfiguration(k).perform(context) for k in (*defaults.SIM, "bundle", "namespace", "preference")}
    n_agents = len(bundles.read_manifest(cfg["bundle"])["agents"])
    sim_params = {k: type(v)(cfg[k]) for k, v in defaults.SIM.items()}
    agent_params = {"bundle": cfg["bundle"], "task": cfg["task"]}
    if cfg["preference"]:
        omega = [float(x) for x in cfg["preference"].strip("[] ").replace(",", " ").split()]
        sim_params["preference"] = agent_params["initial_preference"] = omega
    sim = Node(package="moma_sim", executable="sim_node", name=graph.SIM_NODE, namespace=cfg["namespace"],
               output="screen", parameters=[sim_params])
    agents = [Node(package="moma_agents", executable="policy_node", name=graph.policy_node_name(i),
                   namespace=cfg["namespace"], output="screen", parameters=[agent_params | {"agent": i}])
              for i in range(n_agents)]
    stop_with_sim = RegisterEventHandler(OnProcessExit(target_action=sim, on_exit=[EmitEvent(event=Shutdown(
        reason="the sim exited"))]))
    return [sim, *agents, stop_with_sim]


def generate_launch_description():
    args = [DeclareLaunchArgument(k, default_value=str(v)) for k, v in defaults.SIM.items()]
    args += [DeclareLaunchArgument("bundle"), DeclareLaunchArgument("namespace", default_value=defaults.NAMESPACE),
             DeclareLaunchArgument("preference", default_value="", description="initial omega, e.g. '[0.8, 0.2]'")]
    return LaunchDescription([*args, OpaqueFunction(function=_nodes)])
