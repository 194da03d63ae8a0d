"""moma-urdf TASK [--out FILE]: the URDF the sim publishes on robot_description, written for a task; bad input is
one line and exit 2."""
import subprocess

import pytest
import yourdfpy

from conftest import BIN


@pytest.mark.parametrize("task, links", [("HalfCheetah-2x3", 8), ("Walker2d-2x3", 8)])
def test_writes_a_urdf_that_parses(task, links, tmp_path):
    out = tmp_path / "robot.urdf"
    proc = subprocess.run([str(BIN / "moma-urdf"), task, "--out", str(out)], capture_output=True, text=True,
                          timeout=120)
    assert proc.returncode == 0, proc.stderr
    urdf = yourdfpy.URDF.load(str(out), build_scene_graph=True, load_meshes=False)
    assert urdf.validate() and urdf.robot.name == task and len(urdf.link_map) == links
    from moma_ac.core import testbed
    from moma_ac.deploy import robot_model
    assert out.read_text() == robot_model.for_env(testbed.make(task)).urdf()  # the sim's robot_description
    stdout = subprocess.run([str(BIN / "moma-urdf"), task], capture_output=True, text=True, timeout=120)
    assert stdout.returncode == 0 and stdout.stdout == out.read_text()


@pytest.mark.parametrize("args, message", [(["Nope-1x1"], "unknown task id 'Nope-1x1'"),
                                           (["HalfCheetah-2x3", "--out", "/nonexistent/dir/r.urdf"], "cannot write"),
                                           (["momaland:catch_v0"], "has no MuJoCo model")])
def test_bad_input_is_one_line_and_exit_2(args, message):
    proc = subprocess.run([str(BIN / "moma-urdf"), *args], capture_output=True, text=True, timeout=120)
    assert proc.returncode == 2 and message in proc.stderr and len(proc.stderr.strip().splitlines()) == 1, proc.stderr
