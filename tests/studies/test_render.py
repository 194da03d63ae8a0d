"""moma-render: offscreen MuJoCo frames of a bundle's team, side by side per omega, as a GIF."""
import os
import stat

import numpy as np
from PIL import Image

from conftest import run_cli
from moma_ac.util.io import atomic_write_bytes, new_temp_dir, remove_temp_leftovers
from processes import assert_one_line_error


def test_render_writes_one_panel_per_omega_and_labels_returns(tmp_path, actor_and_bundle):
    _, bundle = actor_and_bundle
    out = tmp_path / "demo.gif"
    proc = run_cli("moma-render", bundle, "--omega", "1", "0", "--omega", "0.2", "0.8", "--omega", "0", "1",
                   "--steps", "6", "--width", "64", "--height", "48", "--out", out)
    assert proc.returncode == 0 and "deprecated" not in proc.stderr, proc.stderr  # (PyOpenGL may print a line)
    assert proc.stdout.count("6 frames") == 3 and "omega=(0.2, 0.8)" in proc.stdout
    gif = Image.open(out)
    assert gif.size == (3 * 64, 48) and gif.n_frames == 6
    frames = []
    for k in (0, 5):
        gif.seek(k)
        frames.append(np.asarray(gif.convert("RGB"), dtype=np.int16))
    assert np.abs(frames[0] - frames[1]).sum() > 0  # the scene moves (and the return labels change)
    assert frames[0].std() > 10  # a rendered scene, not a blank image


def test_render_bad_input(tmp_path, actor_and_bundle):
    _, bundle = actor_and_bundle
    assert_one_line_error(run_cli("moma-render", bundle, "--omega", "a", "b", "--out", tmp_path / "x.gif"),
                          "'a' is not a number")
    assert_one_line_error(run_cli("moma-render", bundle, "--omega", "1", "0", "0", "--out", tmp_path / "x.gif"),
                          "preference [1.0, 0.0, 0.0] has 3 values, expected 2")
    assert_one_line_error(run_cli("moma-render", tmp_path / "none", "--out", tmp_path / "x.gif"), "is not a directory")
    assert not (tmp_path / "x.gif").exists()


def test_atomic_writes_get_normal_modes(tmp_path):
    old = os.umask(0o022)
    try:
        atomic_write_bytes(tmp_path / "f", b"x")
        d = new_temp_dir(tmp_path / "bundle")
    finally:
        os.umask(old)
    assert stat.S_IMODE((tmp_path / "f").stat().st_mode) == 0o644
    assert stat.S_IMODE(d.stat().st_mode) == 0o755


def test_temp_leftovers_of_a_killed_writer_are_removed_and_nothing_else(tmp_path):
    (tmp_path / ".metrics.csv.ab12cd.tmp").write_text("half")  # what atomic_write_bytes leaves on SIGKILL
    (tmp_path / ".checkpoint.ef34gh.tmp").mkdir()  # and new_temp_dir
    (tmp_path / ".checkpoint.ef34gh.tmp" / "model.safetensors").write_bytes(b"x")
    (tmp_path / ".checkpoint.old").mkdir()  # replace_dir's aside copy may be the only one: kept
    (tmp_path / "metrics.csv").write_text("whole")
    removed = remove_temp_leftovers(tmp_path)
    assert sorted(p.name for p in removed) == [".checkpoint.ef34gh.tmp", ".metrics.csv.ab12cd.tmp"]
    assert sorted(p.name for p in tmp_path.iterdir()) == [".checkpoint.old", "metrics.csv"]
