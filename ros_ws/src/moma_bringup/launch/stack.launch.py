"""ros2 launch moma_bringup stack.launch.py bundle:=/path/to/bundle [task:=...] [mode:=...] [n_agents:=2]

For a full ROS 2 Jazzy install; same defaults as `moma-stack up` (moma_bringup.defaults)."""
from launch import LaunchDescription
from launch.actions import DeclareLaunchArgument, OpaqueFunction
from launch.substitutions import LaunchConfiguration
from launch_ros.actions import Node

from moma_ac import bundle as bundles
from moma_bringup import defaults


def _nodes(context):
    cfg = {k: LaunchConfiguration(k).perform(context) for k in (*defaults.SIM, "bundle", "namespace")}
    n_agents = len(bundles.read_manifest(cfg["bundle"])["agents"])
    sim = Node(package="moma_sim", executable="sim_node", name="moma_sim", output="screen",
               parameters=[{k: type(v)(cfg[k]) for k, v in defaults.SIM.items()} | {"namespace": cfg["namespace"]}])
    agents = [Node(package="moma_agents", executable="policy_node", name=f"moma_policy_{i}", output="screen",
                   parameters=[{"bundle": cfg["bundle"], "agent": i, "namespace": cfg["namespace"]}])
              for i in range(n_agents)]
    return [sim, *agents]


def generate_launch_description():
    args = [DeclareLaunchArgument(k, default_value=str(v)) for k, v in defaults.SIM.items()]
    args += [DeclareLaunchArgument("bundle"), DeclareLaunchArgument("namespace", default_value=defaults.NAMESPACE)]
    return LaunchDescription([*args, OpaqueFunction(function=_nodes)])
