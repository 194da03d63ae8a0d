"""No command loses data (issue 38): moma-export writes a bundle only where it replaces nothing but a previous
bundle. Through the installed CLI, with every file's bytes compared before and after."""
import hashlib
import json
import shutil

import pytest

from conftest import run_cli
from processes import assert_one_line_error

TRAIN = ["--steps", "30", "--learning-starts", "10", "--batch-size", "8", "--eval-weights", "2", "--eval-episodes", "1",
         "--max-episode-steps", "10", "--no-progress"]


def tree(root):
    """Every file under root (sha256 of its bytes) and every directory: what a refusal must leave as it was."""
    return {p.relative_to(root).as_posix(): hashlib.sha256(p.read_bytes()).hexdigest() if p.is_file() else "dir"
            for p in sorted(root.rglob("*"))}


@pytest.fixture(scope="module")
def trained(tmp_path_factory):
    run = tmp_path_factory.mktemp("trained") / "run"
    proc = run_cli("moma-train", *TRAIN, "--out", run)
    assert proc.returncode == 0, proc.stderr
    return run


@pytest.fixture
def run(tmp_path, trained):
    """A copy of the trained run at tmp_path/runs/run, beside other files (tmp_path/runs/notes.txt)."""
    dest = tmp_path / "runs" / "run"
    shutil.copytree(trained, dest)
    (tmp_path / "runs" / "notes.txt").write_text("kept\n")
    return dest


def _out(case, tmp_path, run):
    if case == "non-empty directory":
        (tmp_path / "mine").mkdir()
        (tmp_path / "mine" / "results.csv").write_text("1,2\n")
        return tmp_path / "mine"
    if case == "a file":
        (tmp_path / "report.txt").write_text("mine\n")
        return tmp_path / "report.txt"
    if case == "the run directory":
        return run
    if case == "the run's parent":
        return run.parent
    if case == "an ancestor of the run":
        return tmp_path
    if case == "another run directory":
        other = tmp_path / "other"
        shutil.copytree(run, other)
        return other
    if case == "the run's checkpoint":
        return run / "checkpoint"
    if case == "a link":
        (tmp_path / "link").symlink_to(run.parent)
        return tmp_path / "link"
    raise AssertionError(case)


@pytest.mark.parametrize("case,text", [
    ("non-empty directory", "holds files and is not a bundle"),
    ("a file", "is a file"),
    ("the run directory", "is the run"),
    ("the run's parent", "holds the run"),
    ("an ancestor of the run", "holds the run"),
    ("another run directory", "is a training run's directory"),
    ("the run's checkpoint", "is something the run"),
    ("a link", "is a symbolic link"),
])
def test_export_refuses_an_out_that_holds_other_data_and_touches_nothing(tmp_path, run, case, text):
    """Before: `--out DIR` deleted whatever DIR held (`--out RUN`: the run's checkpoint/ and config.json)."""
    out = _out(case, tmp_path, run)
    before = tree(tmp_path)
    for force in ([], ["--force"]):  # --force replaces a previous bundle only
        proc = run_cli("moma-export", run, "--out", out, *force)
        assert_one_line_error(proc, text)
        assert proc.returncode == 2 and proc.stdout == ""
        assert tree(tmp_path) == before, (case, force)


def test_force_replaces_a_previous_bundle_and_nothing_else(tmp_path, run):
    out = tmp_path / "bundle"
    assert run_cli("moma-export", run, "--out", out).returncode == 0
    first = tree(tmp_path)
    # again without --force: refused, the bundle as it was
    assert_one_line_error(run_cli("moma-export", run, "--out", out), "already holds a bundle: pass --force")
    assert tree(tmp_path) == first
    # with --force: replaced (a new manifest), nothing beside it changed, no temp or .old left
    (out / "manifest.json").write_text((out / "manifest.json").read_text().replace('"created"', '"created_before"'))
    proc = run_cli("moma-export", run, "--out", out, "--force")
    assert proc.returncode == 0, proc.stderr
    assert "created_before" not in (out / "manifest.json").read_text()
    after = tree(tmp_path)
    assert {k for k in after if not k.startswith("bundle/")} == {k for k in first if not k.startswith("bundle/")}
    assert all(after[k] == first[k] for k in after if not k.startswith("bundle/"))
    # an empty directory is written into; a directory with a manifest of something else is no bundle
    (tmp_path / "empty").mkdir()
    assert run_cli("moma-export", run, "--out", tmp_path / "empty").returncode == 0
    fake = tmp_path / "fake"
    fake.mkdir()
    (fake / "manifest.json").write_text(json.dumps({"format": "something-else"}))
    before = tree(tmp_path)
    assert_one_line_error(run_cli("moma-export", run, "--out", fake, "--force"), "is not a bundle")
    assert tree(tmp_path) == before


def test_export_into_a_new_directory_inside_the_run_keeps_the_run(tmp_path, run):
    """`moma-export RUN --out RUN/bundle` (results/paper-study/run.sh's form) writes beside the run's files."""
    before = tree(run)
    for force in ([], ["--force"]):
        proc = run_cli("moma-export", run, "--out", run / "bundle", *force)
        assert proc.returncode == 0, proc.stderr
        after = tree(run)
        assert {k: v for k, v in after.items() if k != "bundle" and not k.startswith("bundle/")} == before
        assert (run / "bundle" / "manifest.json").is_file()
