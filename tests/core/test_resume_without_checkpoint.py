"""--resume of a run directory with no checkpoint left anywhere (issue 38): a run that had one (an evaluation's
metrics row, each followed by a checkpoint, or progress.json's checkpoint_step) is refused with one line and left
as it was, never started over from step 0; a run stopped before its first checkpoint has nothing to resume and
starts over with one warning (a sweep rerun after a crash must not stop at such a run)."""
import json
import shutil
import warnings

import pytest

from conftest import run_cli
from interrupted import assert_ended_alike
from test_checkpoint import TRAIN, base, copy_of, trainer, whole  # noqa: F401  (fixtures)
from moma_ac.util import errors
from moma_ac.util.errors import MomaError

MomaWarning = getattr(errors, "MomaWarning", UserWarning)


def stopped_before_its_first_checkpoint(out, episodes=2):
    """A run killed after `episodes` episodes, before its first checkpoint (episode 4's evaluation)."""
    t, done = trainer(out), []
    real = t.run_episode

    def episode():
        if len(done) == episodes:
            raise KeyboardInterrupt
        done.append(1)
        return real()
    t.run_episode = episode
    with pytest.raises(KeyboardInterrupt):
        t.train()
    assert not (out / "checkpoint").exists() and not (out / "metrics.csv").exists()
    assert json.loads((out / "progress.json").read_text())["checkpoint_step"] == 0


def test_a_run_stopped_before_its_first_checkpoint_starts_over_with_one_warning_and_ends_alike(tmp_path, whole):
    full, _ = whole
    out = tmp_path / "run"
    stopped_before_its_first_checkpoint(out)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        run = trainer(out, resume=True)
    said = [str(w.message) for w in caught if issubclass(w.category, MomaWarning)]
    assert len(said) == 1 and "before its first checkpoint: nothing to resume, starting it over" in said[0], said
    assert run.state["step"] == 0
    run.train()
    assert_ended_alike(full, run, out / "metrics.json")
    # the CLI: one warning line, exit 0
    out = tmp_path / "cli"
    stopped_before_its_first_checkpoint(out)
    proc = run_cli("moma-train", *TRAIN, "--out", out, "--resume")
    lines = [l for l in proc.stderr.splitlines() if l.strip()]
    assert proc.returncode == 0 and len(lines) == 1 and "warning: " in lines[0] and "starting it over" in lines[0], lines


def test_a_run_whose_checkpoint_is_gone_is_refused_though_only_its_progress_says_it_had_one(tmp_path, base):
    """No metrics row (checkpoints by --checkpoint-every only, as an outer-loop member's): progress.json's
    checkpoint_step is what tells it from a run stopped before its first."""
    out = copy_of(base, tmp_path)
    shutil.rmtree(out / "checkpoint")
    for name in ("metrics.csv", "metrics.json"):
        (out / name).unlink()
    files = lambda: {p.name: p.read_bytes() for p in out.iterdir() if p.is_file() and p.name != ".run.lock"}
    before = files()
    with pytest.raises(MomaError, match=r"had a checkpoint \(progress.json: a checkpoint at step \d+; stopped at step "
                                        r"\d+\) but no checkpoint to resume from; nothing was changed"):
        trainer(out, resume=True)
    assert files() == before
