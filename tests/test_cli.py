"""Bad input on the offline CLIs: one clear line on stderr, non-zero exit, no traceback."""
import json

import pytest

from conftest import run_cli


def assert_one_line_error(proc, text):
    assert proc.returncode != 0
    lines = [l for l in proc.stderr.splitlines() if l.strip()]
    assert len(lines) == 1, proc.stderr
    assert "Traceback" not in proc.stderr and text in lines[0], proc.stderr


@pytest.mark.parametrize("args,text", [
    (["--task", "Cheetah-7x7"], "unknown task id 'Cheetah-7x7'"),
    (["--algo", "ppo"], "unknown algorithm 'ppo'"),
    (["--steps", "0"], "--steps must be > 0"),
    (["--steps", "-5"], "--steps must be > 0"),
    (["--out", "/proc/moma/run", "--steps", "10"], "is not writable"),
])
def test_train_bad_input(args, text, tmp_path):
    proc = run_cli("moma-train", *args, cwd=tmp_path)
    assert_one_line_error(proc, text)


def test_eval_and_export_bad_targets(tmp_path, actor_and_bundle):
    _, path = actor_and_bundle
    assert_one_line_error(run_cli("moma-eval", tmp_path / "nothing"), "not a run directory")
    assert_one_line_error(run_cli("moma-export", tmp_path, "--out", tmp_path / "b"), "not a run directory")
    m = json.loads((path / "manifest.json").read_text())
    m["agents"][1]["sha256"] = "f" * 64
    (path / "manifest.json").write_text(json.dumps(m))
    assert_one_line_error(run_cli("moma-eval", path, "--weights", "2", "--episodes", "1"), "sha256 does not match")


def test_train_refuses_to_overwrite_a_run(tmp_path):
    args = ["--steps", "30", "--learning-starts", "10", "--batch-size", "8", "--eval-weights", "2",
            "--eval-episodes", "1", "--max-episode-steps", "10", "--out", tmp_path / "r", "--no-progress"]
    assert run_cli("moma-train", *args).returncode == 0
    assert_one_line_error(run_cli("moma-train", *args), "pass --resume")
