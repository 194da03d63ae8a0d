"""No command loses data (issue 38): moma-export writes a bundle only where it replaces nothing but a previous
bundle, and moma-eval writes nothing into a bundle without --record; a malformed manifest is one line, exit 2.
Each through the installed CLI, with every file's bytes compared before and after."""
import hashlib
import json
import shutil

import pytest

from conftest import REPO, run_cli
from processes import assert_one_line_error
from manifests import DELETE, edit_manifest

TRAIN = ["--steps", "30", "--learning-starts", "10", "--batch-size", "8", "--coverage-omegas", "2", "--eval-episodes", "1",
         "--max-episode-steps", "10", "--no-progress"]
EVAL = ["--coverage-omegas", "2", "--eum-omegas", "2", "--episodes", "1"]  # a few seconds on a shipped bundle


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


@pytest.mark.parametrize("name", ["checkpoint", ".checkpoint.old", ".checkpoint.abc.tmp", "config.json",
                                  "metrics.csv/x", "progress.json", "done.json", ".run.lock", "tb"])
def test_export_refuses_the_names_a_killed_run_uses_and_keeps_its_aside_checkpoint(tmp_path, run, name):
    """Before: with checkpoint/ left aside by a kill (.checkpoint.old), `--out RUN/checkpoint` was a new path
    inside the run and replace_dir deleted RUN/.checkpoint.old, the only checkpoint: the run could not resume."""
    (run / "checkpoint").rename(run / ".checkpoint.old")
    cfg = json.loads((run / "config.json").read_text())
    cfg["run"]["tensorboard"] = str(run / "tb")
    (run / "config.json").write_text(json.dumps(cfg))
    before = tree(tmp_path)
    for force in ([], ["--force"]):
        proc = run_cli("moma-export", run, "--out", run / name, *force)
        assert proc.returncode == 2 and proc.stdout == "", proc.stderr
        assert_one_line_error(proc, "is something the run")
        assert tree(tmp_path) == before, (name, force)


def test_export_never_touches_an_existing_dot_old_beside_its_out(tmp_path, run):
    """Before: replace_dir deleted `.NAME.old` beside `--out NAME` unconditionally: a user's directory, or the
    very run being exported (`moma-export X/.b.old --out X/b`)."""
    (tmp_path / ".mybundle.old").mkdir()
    (tmp_path / ".mybundle.old" / "notes.txt").write_text("precious\n")
    for force in ([], ["--force"]):
        assert run_cli("moma-export", run, "--out", tmp_path / "mybundle", *force).returncode == 0
        assert (tmp_path / ".mybundle.old" / "notes.txt").read_text() == "precious\n"
    aside = tmp_path / "x" / ".b.old"
    shutil.copytree(run, aside)
    before = tree(aside)
    for force in ([], ["--force"]):
        proc = run_cli("moma-export", aside, "--out", tmp_path / "x" / "b", *force)
        assert proc.returncode == 0, proc.stderr
        assert tree(aside) == before
    assert sorted(p.name for p in (tmp_path / "x").iterdir()) == [".b.old", "b"]  # no aside copy left either


@pytest.mark.parametrize("extra", ["a run", "a file", "a link"])
def test_force_refuses_a_bundle_holding_what_no_export_writes(tmp_path, run, extra):
    """Before: `--force` over a bundle deleted a run (or any file) put inside it."""
    out = tmp_path / "B"
    assert run_cli("moma-export", run, "--out", out, "--onnx").returncode == 0
    if extra == "a run":
        shutil.copytree(run, out / "myrun")
    elif extra == "a file":
        (out / "thesis.tex").write_text("mine\n")
    else:
        (tmp_path / "precious").mkdir()
        (tmp_path / "precious" / "a.txt").write_text("keep\n")
        (out / "link").symlink_to(tmp_path / "precious")
    before = tree(tmp_path)
    proc = run_cli("moma-export", run, "--out", out, "--force")
    assert proc.returncode == 2 and proc.stdout == "", proc.stderr
    assert_one_line_error(proc, {"a run": "myrun/", "a file": "thesis.tex", "a link": "link"}[extra])
    assert tree(tmp_path) == before


@pytest.fixture
def shipped(tmp_path):
    """A copy of the shipped Hopper-3x1 bundle (its files as shipped: metrics.json, front.png, TRAINING.md, ...)."""
    dest = tmp_path / "bundle"
    shutil.copytree(REPO / "bundles" / "Hopper-3x1", dest)
    return dest


def test_eval_writes_nothing_into_a_bundle_without_record(tmp_path, shipped):
    """Before: moma-eval BUNDLE rewrote BUNDLE/front.png, a shipped file, on every evaluation."""
    work = tmp_path / "work"
    work.mkdir()
    before = tree(shipped)
    proc = run_cli("moma-eval", shipped, *EVAL, cwd=work)
    assert proc.returncode == 0, proc.stderr
    assert tree(shipped) == before and not any(work.iterdir())  # no plot anywhere without --png
    assert "consistency_gap=" in proc.stdout and "front plot" not in proc.stdout
    out = tmp_path / "out"
    proc = run_cli("moma-eval", shipped, *EVAL, "--png", out / "front.png", "--json", out / "eval.json", cwd=work)
    assert proc.returncode == 0, proc.stderr
    assert tree(shipped) == before and (out / "front.png").is_file() and (out / "eval.json").is_file()
    # a --png or --json inside the bundle is refused before the evaluation, without --record
    for flag, name in (("--png", "front.png"), ("--json", "metrics.json")):
        assert_one_line_error(run_cli("moma-eval", shipped, *EVAL, flag, shipped / name), "only with --record")
        assert tree(shipped) == before


def test_eval_png_at_a_hardlink_of_a_bundle_file_leaves_the_bundle_file(tmp_path, shipped):
    """Before: savefig wrote --png in place, so a hardlink to the bundle's front.png rewrote the bundle's file."""
    link = tmp_path / "front-link.png"
    link.hardlink_to(shipped / "front.png")
    before = tree(shipped)
    proc = run_cli("moma-eval", shipped, *EVAL, "--png", link)
    assert proc.returncode == 0, proc.stderr
    assert tree(shipped) == before
    assert link.read_bytes() != (shipped / "front.png").read_bytes() and link.stat().st_nlink == 1
    assert not list(tmp_path.glob(".*.tmp"))


def test_eval_record_writes_the_evaluation_into_the_bundle(tmp_path, shipped):
    before = tree(shipped)
    proc = run_cli("moma-eval", shipped, *EVAL, "--record", "--threads", "1", cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr
    after = tree(shipped)
    assert set(after) == set(before)
    changed = {k for k in after if after[k] != before[k]}
    assert {"manifest.json", "metrics.json", "front.png", "per_omega.png", "TRAINING.md"} == changed
    recorded = json.loads((shipped / "metrics.json").read_text())
    assert recorded["eval_weights"] == 2 and "consistency_gap" in recorded and recorded["protocol"] == "report"
    assert "consistency_gap" in (shipped / "TRAINING.md").read_text()


def test_eval_protocol_and_debiased_are_recorded_with_their_figures(tmp_path, shipped):
    """issue 40: moma-eval --protocol select|report|heldout (default report) and --debiased; --record writes the
    protocol beside the figures, --record-reproduction refuses another protocol than the recorded one."""
    proc = run_cli("moma-eval", shipped, *EVAL, "--protocol", "heldout", "--debiased", "--record", "--threads", "1",
                   cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr
    assert "eu_cs_debiased=" in proc.stdout and "consistency_debiased=" in proc.stdout and "heldout protocol" in proc.stdout
    recorded = json.loads((shipped / "metrics.json").read_text())
    assert recorded["protocol"] == "heldout" and {"eu_cs_debiased", "consistency_debiased"} <= set(recorded)
    assert recorded["utility_weights"] == [[0.5, 0.5]]  # the midpoint of the 2-omega grid
    assert_one_line_error(run_cli("moma-eval", shipped, *EVAL, "--record-reproduction"), "--protocol heldout")
    assert_one_line_error(run_cli("moma-eval", shipped, *EVAL, "--protocol", "select", "--debiased"),
                          "selection protocol's starts")


def test_eval_record_reproduction_without_a_recorded_evaluation_is_one_line(tmp_path, shipped):
    (shipped / "metrics.json").unlink()
    before = tree(shipped)
    assert_one_line_error(run_cli("moma-eval", shipped, *EVAL, "--record-reproduction"), "metrics.json' is missing")
    assert_one_line_error(run_cli("moma-eval", REPO / "bundles" / "Hopper-3x1", *EVAL, "--record-reproduction"),
                          "use the recorded protocol")  # refused before the evaluation, the shipped bundle untouched
    assert tree(shipped) == before


def test_eval_record_reproduction_refuses_metrics_measured_with_other_episode_lengths(tmp_path, run, shipped):
    """Before: metrics of a run evaluated on 10-step episodes could be 'reproduced' by moma-eval's 1000-step ones:
    the bundle's metrics now record eval_max_episode_steps, and --record-reproduction compares it too."""
    proc = run_cli("moma-export", run, "--out", tmp_path / "b")
    assert proc.returncode == 0, proc.stderr
    assert json.loads((tmp_path / "b" / "manifest.json").read_text())["metrics"]["eval_max_episode_steps"] == 10
    recorded = json.loads((shipped / "metrics.json").read_text())
    recorded["eval_max_episode_steps"] = 10
    (shipped / "metrics.json").write_text(json.dumps(recorded))
    before = tree(shipped)
    weights = ["--coverage-omegas", recorded["eval_weights"], "--eum-omegas", recorded["eval_utility_weights"],
               "--episodes", recorded["eval_episodes"]]
    proc = run_cli("moma-eval", shipped, *weights, "--record-reproduction")
    assert proc.returncode == 2
    assert_one_line_error(proc, "episodes of 10 steps")
    assert tree(shipped) == before


@pytest.mark.parametrize("key,value,text", [
    ("agents.0.observation", DELETE, "agents[0]: field observation is missing"),
    ("agents.2.observation", DELETE, "agents[2]: field observation is missing"),
    ("agents.1.observation_clip", DELETE, "agents[1]: field observation_clip is missing"),
    ("agents.0.act_dim", "1", "agents[0]: field act_dim must be a positive integer"),
    ("agents.0.observation", [["thigh_joint", "torque"]], "agents[0]: field observation must be"),
    ("network.hidden", 256, "field network.hidden must be a list of positive integers"),
    ("omega_dim", "2", "field omega_dim must be a positive integer"),
    ("control_dt", DELETE, "field control_dt is missing"),
])
def test_eval_of_a_bundle_with_a_bad_manifest_field_is_one_line(shipped, key, value, text):
    """Before: a KeyError or TypeError traceback (or, for a string act_dim, no complaint at all). Every field the
    loaders read: tests/deploy/test_manifest_fields.py."""
    path = shipped / "manifest.json"
    m = json.loads(path.read_text())
    edit_manifest(m, key, value)
    path.write_text(json.dumps(m))
    proc = run_cli("moma-eval", shipped, *EVAL)
    assert proc.returncode == 2, proc.stderr
    assert_one_line_error(proc, text)


def test_distill_refuses_an_out_that_holds_other_data_before_distilling(tmp_path, actor_and_bundle):
    """Before: moma-distill ran its whole distillation, then replaced --out whatever it held."""
    _, teacher = actor_and_bundle
    mine = tmp_path / "mine"
    mine.mkdir()
    (mine / "results.csv").write_text("1,2\n")
    before = tree(tmp_path)
    tiny = ["--candidates", "3", "--candidate-episodes", "1", "--iterations", "1", "--episodes", "4", "--tolerance",
            "0", "--max-episode-steps", "12", "--no-progress"]
    assert_one_line_error(run_cli("moma-distill", teacher, "--out", mine, *tiny), "holds files and is not a bundle")
    assert tree(tmp_path) == before
