"""ros_ws as a ROS user meets it: `colcon build` as typed on a fresh copy, nothing shadowing `launch`, and
package.xml files rosdep can resolve."""
import os
import shutil
import subprocess
import xml.etree.ElementTree as ET

from conftest import REPO

SRC = REPO / "ros_ws" / "src"


def packages(src=SRC) -> dict:
    """name -> package.xml root, for every package colcon builds (not those under a COLCON_IGNORE)."""
    out = {}
    for xml in src.rglob("package.xml"):
        if not any((d / "COLCON_IGNORE").exists() for d in xml.parents if d.is_relative_to(src)):
            root = ET.parse(xml).getroot()
            out[root.findtext("name")] = root
    return out


def plain_shell(command: str, cwd, timeout: float) -> subprocess.CompletedProcess:
    """`bash -c command` in a new login's environment: no ROS or venv variable of this test session's."""
    env = {"HOME": os.environ["HOME"], "PATH": "/usr/local/bin:/usr/bin:/bin", "LANG": "C.UTF-8"}
    return subprocess.run(["bash", "-c", command], cwd=cwd, env=env, capture_output=True, text=True,
                          timeout=timeout)


def test_colcon_build_as_typed_builds_every_package_of_a_fresh_copy(tmp_path):
    ws = tmp_path / "ros_ws"
    shutil.copytree(SRC, ws / "src", ignore=shutil.ignore_patterns("__pycache__"))
    build = plain_shell(f". {REPO}/.venv/bin/activate && cd ros_ws && colcon build", tmp_path, 1800)
    (tmp_path / "colcon-build.log").write_text(build.stdout + build.stderr)
    assert build.returncode == 0, (build.stdout + build.stderr)[-4000:]
    for name in packages(ws / "src"):
        assert (ws / "install" / name / "share" / name / "package.xml").exists(), name
    # the fresh workspace is usable: its own messages import and construct, from its own install/
    use = plain_shell(f". {REPO}/.venv/bin/activate && . ros_ws/install/setup.bash && python -c '"
                      "import moma_interfaces.msg as m; m.AgentObservation(); print(m.__file__)'", tmp_path, 120)
    assert use.returncode == 0, use.stdout + use.stderr
    assert use.stdout.strip().startswith(str(ws / "install" / "moma_interfaces")), use.stdout


def test_nothing_shadows_launch(tmp_path):
    """ROS's `launch` imports as itself: the venv's path holds the ROS packages' Python packages, not their roots
    (moma_bringup/launch/ imported as a namespace package `launch`, an ImportError of unknown location for
    `from launch import LaunchDescription`); with install/setup.bash sourced too, an installed `launch` wins."""
    venv = plain_shell(f". {REPO}/.venv/bin/activate && python -c 'import importlib.util as u; "
                       "s = u.find_spec(\"launch\"); print(s and list(s.submodule_search_locations or [s.origin]))'",
                       tmp_path, 120)
    assert venv.returncode == 0 and venv.stdout.strip() == "None", venv.stdout + venv.stderr
    real = tmp_path / "site" / "launch"  # a regular package, as ROS installs launch: last on the path
    real.mkdir(parents=True)
    (real / "__init__.py").write_text("class LaunchDescription:\n    pass\n")
    sourced = plain_shell(f". {REPO}/.venv/bin/activate && . {REPO}/ros_ws/install/setup.bash && "
                          f"PYTHONPATH=$PYTHONPATH:{real.parent} python -c 'from launch import LaunchDescription; "
                          "import launch; print(launch.__file__)'", tmp_path, 120)
    assert sourced.returncode == 0 and sourced.stdout.strip() == str(real / "__init__.py"), sourced.stdout + sourced.stderr


# What each Python import needs, as rosdep keys: rosdistro's rosdep/python.yaml (python3-numpy, python3-yaml,
# python3-flask, python3-werkzeug, python3-mujoco-pip exist there), else ros_ws/rosdep.yaml; a ROS package's
# module is its package name (rclpy, std_msgs, launch_ros, ...: all in rosdistro's jazzy/distribution.yaml)
IMPORT_KEYS = {"numpy": "python3-numpy", "yaml": "python3-yaml", "flask": "python3-flask",
               "werkzeug": "python3-werkzeug", "plotly": "python3-plotly-pip", "mcap": "python3-mcap-pip"}
ROSDISTRO_PYTHON_KEYS = {"python3-numpy", "python3-yaml", "python3-flask", "python3-werkzeug", "python3-mujoco-pip",
                         "python3-pytest"}
ROSDISTRO_JAZZY_PACKAGES = {"rclpy", "std_msgs", "sensor_msgs", "geometry_msgs", "visualization_msgs", "tf2_msgs",
                            "std_srvs", "rosgraph_msgs", "diagnostic_msgs", "lifecycle_msgs", "rcl_interfaces",
                            "launch", "launch_ros", "ament_cmake", "rosidl_default_generators",
                            "rosidl_default_runtime"}


def imported_modules(paths) -> set:
    import ast
    out = set()
    for path in paths:
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, ast.Import):
                out |= {a.name.split(".")[0] for a in node.names}
            elif isinstance(node, ast.ImportFrom) and node.level == 0:
                out.add(node.module.split(".")[0])
    return out


def test_package_xml_declares_every_import_with_a_key_rosdep_resolves():
    import sys
    manifests = packages()
    own_keys = set(yaml_keys(REPO / "ros_ws" / "rosdep.yaml"))
    for name, root in manifests.items():
        declared = {e.text for tag in ("depend", "exec_depend", "build_depend", "buildtool_depend", "test_depend")
                    for e in root.findall(tag)}
        for key in declared:  # each key is a workspace package, a rosdistro key, or ours
            assert key in manifests or key in ROSDISTRO_JAZZY_PACKAGES | ROSDISTRO_PYTHON_KEYS | own_keys, (name, key)
        if root.find("export/build_type").text != "ament_python":
            continue
        src = SRC / name
        modules = imported_modules([*src.joinpath(name).rglob("*.py"), *src.glob("launch/*.py")])
        needed = {IMPORT_KEYS.get(m, m) for m in modules - set(sys.stdlib_module_names) - {name}}
        assert needed <= declared, f"{name}/package.xml does not declare {sorted(needed - declared)}"


def yaml_keys(path) -> dict:
    import yaml
    return yaml.safe_load(path.read_text())
