"""Checkpoints survive any kill and any damage (issue 38): a run SIGKILLed at each step of writing a checkpoint
resumes from the checkpoint that step left (the previous one, aside, or the one written in full) and ends like the
run never interrupted; a run with records but no usable checkpoint is refused, never started over; a damaged
file (flipped bytes, cut short, values no run writes) is refused with one line and exit 2, and so is a full disk;
a checkpoint written before checksums existed resumes with one warning."""
import json
import re
import shutil
import signal
import subprocess
import sys
import warnings
from pathlib import Path

import numpy as np
import pytest
import torch
from safetensors.torch import load_file, save_file

from conftest import run_cli
from interrupted import assert_ended_alike, kill_after_checkpoints
from killed_checkpoint import CFG, RUN
from processes import assert_one_line_error
from moma_ac.core import checkpoint
from moma_ac.core.algos import make_config
from moma_ac.core.training import RunConfig, Trainer
from moma_ac.util import errors
from moma_ac.util.errors import MomaError

MomaWarning = getattr(errors, "MomaWarning", UserWarning)  # (so that this file runs on the version before, and fails)

HELPER = Path(__file__).resolve().parents[1] / "helpers" / "killed_checkpoint.py"
TRAIN = ["--task", RUN["task"], "--steps", RUN["steps"], "--seed", RUN["seed"], "--eval-every-episodes",
         RUN["eval_every_episodes"], "--coverage-omegas", RUN["eval_weights"], "--eum-omegas", RUN["utility_weights"],
         "--eval-episodes", RUN["eval_episodes"], "--max-episode-steps", RUN["max_episode_steps"], "--checkpoint-every",
         RUN["checkpoint_every"], "--threads", RUN["threads"], "--learning-starts", CFG["learning_starts"],
         "--batch-size", CFG["batch_size"], "--hidden", *CFG["hidden"], "--no-progress"]


def trainer(out, resume=False, **run):
    return Trainer(RunConfig(out=str(out), **{**RUN, **run}), make_config("moma-td3", **CFG), resume=resume,
                   progress=False)


def resumed(out):
    """The Trainer resumed from `out`, and the MomaWarnings it gave."""
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        t = trainer(out, resume=True)
    return t, [str(w.message) for w in caught if issubclass(w.category, MomaWarning)]


@pytest.fixture(scope="module")
def whole(tmp_path_factory):
    """The uninterrupted run, and the steps its checkpoints were written at."""
    t, steps = trainer(tmp_path_factory.mktemp("whole") / "run"), []
    save = t.save_checkpoint
    t.save_checkpoint = lambda: (save(), steps.append(t.state["step"]))
    t.train()
    assert len(steps) >= 3
    return t, steps


@pytest.fixture(scope="module")
def base(tmp_path_factory):
    """A run killed (mid-episode) after its 2nd checkpoint: the checkpoint that damage tests damage."""
    out = tmp_path_factory.mktemp("base") / "run"
    with pytest.MonkeyPatch.context() as mp:
        kill_after_checkpoints(trainer(out), mp, n=2)
    return out


def killed(tmp_path, point, n):
    out = tmp_path / "run"
    proc = subprocess.run([sys.executable, str(HELPER), str(out), point, str(n)], capture_output=True, text=True,
                          timeout=300)
    assert proc.returncode == -signal.SIGKILL, proc.stderr[-3000:]
    return out


def layout(out):
    """What a kill left: is checkpoint/ there, is the previous one aside (`.checkpoint[.<random>].old`, not
    empty), how many temp directories."""
    aside = any(p.is_dir() and any(p.iterdir()) for p in out.glob(".checkpoint*.old"))
    return (out / "checkpoint").is_dir(), aside, len(list(out.glob(".checkpoint.*.tmp")))


# (fault point, which checkpoint's write, what it leaves, the checkpoint the resume continues from, its warning)
KILLS = [
    ("model.safetensors:half", 2, (True, False, 1), 1, None),
    ("model.safetensors", 2, (True, False, 1), 1, None),
    ("buffer.npz", 2, (True, False, 1), 1, None),
    ("state.json", 2, (True, False, 1), 1, None),
    ("final->old", 2, (False, True, 1), 1, "resumed from the previous checkpoint"),
    ("tmp->final", 2, (True, True, 0), 2, None),
    ("old removed", 2, (True, False, 0), 2, None),
    ("state.json", 1, (False, False, 1), 1, "resumed from a checkpoint written in full"),
    ("tmp->final", 1, (True, False, 0), 1, None),
]


@pytest.mark.parametrize("point,n,left,source,warning", KILLS, ids=[f"{p}@{n}" for p, n, *_ in KILLS])
def test_a_run_killed_at_each_step_of_a_checkpoint_write_resumes_and_ends_like_the_uninterrupted_run(
        tmp_path, whole, point, n, left, source, warning):
    full, steps = whole
    out = killed(tmp_path, point, n)
    assert layout(out) == left
    run, said = resumed(out)
    assert run.state["step"] == steps[source - 1]
    assert (not said) if warning is None else (len(said) == 1 and warning in said[0]), said
    assert layout(out) == (True, False, 0)  # in place again, the leftovers gone
    run.train()
    assert_ended_alike(full, run, out / "metrics.json")


def test_a_run_killed_before_its_first_checkpoint_was_complete_is_refused_not_started_over(tmp_path):
    out = killed(tmp_path, "buffer.npz", 1)
    assert layout(out) == (False, False, 1) and (out / "metrics.csv").exists()
    before = sorted(p.name for p in out.iterdir())
    with pytest.raises(MomaError, match="holds a run .*metrics.csv.* but no checkpoint to resume from; nothing was "
                                        "changed"):
        trainer(out, resume=True)
    assert sorted(p.name for p in out.iterdir()) == before
    proc = run_cli("moma-train", *TRAIN, "--out", out, "--resume")
    assert proc.returncode == 2
    assert_one_line_error(proc, "but no checkpoint to resume from")
    with pytest.raises(MomaError, match="already holds a run .*pass --resume"):  # nor without --resume
        trainer(out)
    assert sorted(p.name for p in out.iterdir()) == before


def test_the_cli_resumes_a_run_killed_between_its_renames_with_one_line_and_ends_alike(tmp_path, whole):
    full, _ = whole
    out = killed(tmp_path, "final->old", 2)
    proc = run_cli("moma-train", *TRAIN, "--out", out, "--resume")
    assert proc.returncode == 0, proc.stderr
    lines = [l for l in proc.stderr.splitlines() if l.strip()]
    assert len(lines) == 1 and lines[0].startswith("moma-train: warning: ") and "previous checkpoint" in lines[0], lines
    strip = lambda rows: [{k: v for k, v in r.items() if k != "wall_s"} for r in rows]
    assert strip(json.loads((out / "metrics.json").read_text())) == strip(full.state["rows"])


# --- damage -----------------------------------------------------------------------------------------------------

def copy_of(base, tmp_path):
    out = tmp_path / "run"
    shutil.copytree(base, out, ignore=shutil.ignore_patterns(".run.lock"))
    return out


def flip(path, n=4096):
    data = bytearray(path.read_bytes())
    mid = len(data) // 2
    data[mid:mid + n] = bytes(b ^ 0xFF for b in data[mid:mid + n])
    path.write_bytes(bytes(data))


def cut(path):
    path.write_bytes(path.read_bytes()[: path.stat().st_size // 2])


def buffer_with(path, field, index, value):
    with np.load(path) as z:
        fields = {k: z[k].copy() for k in z.files}
    fields[field].reshape(-1)[index] = value
    np.savez(path, **fields)


def model_with(path, key_part, value):
    tensors = load_file(str(path))
    key = next(k for k in tensors if key_part in k and tensors[k].is_floating_point())
    tensors[key].view(-1)[0] = value
    save_file(tensors, str(path))


def strip_checksums(ckpt):
    state = json.loads((ckpt / "state.json").read_text())
    state.pop("sha256", None), state.pop("format_version", None)  # neither was written by the version before
    (ckpt / "state.json").write_text(json.dumps(state))


DAMAGE = {  # name: (damage, the refusal's words) on a checkpoint with checksums
    "4 KiB flipped in the model": (lambda c: flip(c / "model.safetensors"), "model.safetensors does not match its sha256"),
    "model cut short": (lambda c: cut(c / "model.safetensors"), "model.safetensors does not match its sha256"),
    "buffer cut short": (lambda c: cut(c / "buffer.npz"), "buffer.npz does not match its sha256"),
    "1e30 in the buffer": (lambda c: buffer_with(c / "buffer.npz", "reward", 5, 1e30), "buffer.npz does not match"),
    "model missing": (lambda c: (c / "model.safetensors").unlink(), "model.safetensors: No such file"),
    "state edited": (lambda c: (c / "state.json").write_text((c / "state.json").read_text().replace(
        '"episode": ', '"episode": 1', 1)), "state.json does not match its sha256"),
    "state cut short": (lambda c: cut(c / "state.json"), "state.json is unreadable"),
}
LEGACY_DAMAGE = {  # the same without checksums (a checkpoint of the version before): what the values show
    "model cut short": (lambda c: cut(c / "model.safetensors"), "model.safetensors is unreadable"),
    "buffer cut short": (lambda c: cut(c / "buffer.npz"), "buffer.npz is unreadable"),
    "1e30 in the buffer": (lambda c: buffer_with(c / "buffer.npz", "reward", 5, 1e30), "buffer reward (|x| > 1e+08)"),
    "NaN in the buffer": (lambda c: buffer_with(c / "buffer.npz", "obs", 7, np.nan), "buffer obs (not finite)"),
    "action outside [-1, 1]": (lambda c: buffer_with(c / "buffer.npz", "actions", 3, 7.0), "buffer actions"),
    "NaN in a weight": (lambda c: model_with(c / "model.safetensors", "actor.", np.nan), "(not finite)"),
    "inf in an Adam moment": (lambda c: model_with(c / "model.safetensors", "exp_avg_sq", np.inf), "exp_avg_sq"),
}


@pytest.mark.parametrize("case", list(DAMAGE))
def test_a_damaged_checkpoint_is_refused_with_one_line(tmp_path, base, case):
    damage, words = DAMAGE[case]
    out = copy_of(base, tmp_path)
    damage(out / "checkpoint")
    with pytest.raises(MomaError, match=words):
        trainer(out, resume=True)


@pytest.mark.parametrize("case", list(LEGACY_DAMAGE))
def test_a_damaged_checkpoint_without_checksums_is_refused_by_its_values(tmp_path, base, case):
    damage, words = LEGACY_DAMAGE[case]
    out = copy_of(base, tmp_path)
    strip_checksums(out / "checkpoint")
    damage(out / "checkpoint")
    with pytest.raises(MomaError, match=re.escape(words)):
        trainer(out, resume=True)


@pytest.mark.parametrize("case,legacy", [("4 KiB flipped in the model", False), ("model cut short", True),
                                         ("buffer cut short", True), ("1e30 in the buffer", False)])
def test_moma_train_refuses_a_damaged_checkpoint_with_one_line_and_exit_2(tmp_path, base, case, legacy):
    out = copy_of(base, tmp_path)
    if legacy:
        strip_checksums(out / "checkpoint")
    damage, words = (LEGACY_DAMAGE if legacy else DAMAGE)[case]
    damage(out / "checkpoint")
    proc = run_cli("moma-train", *TRAIN, "--out", out, "--resume")
    assert proc.returncode == 2
    assert_one_line_error(proc, words)


def test_a_checkpoint_of_the_version_before_resumes_with_one_warning_and_ends_alike(tmp_path, whole, base):
    """Written, then stripped of what this version adds (the sha256 map): the study in flight's checkpoints."""
    full, _ = whole
    out = copy_of(base, tmp_path)
    strip_checksums(out / "checkpoint")
    run, said = resumed(out)
    assert len(said) == 1 and "has no checksums" in said[0], said
    run.train()
    assert_ended_alike(full, run, out / "metrics.json")
    assert "sha256" in json.loads((out / "checkpoint" / "state.json").read_text())  # its next checkpoints have them
    # through the CLI: one warning line, and it finishes
    out = copy_of(base, tmp_path / "cli")
    strip_checksums(out / "checkpoint")
    proc = run_cli("moma-train", *TRAIN, "--out", out, "--resume")
    lines = [l for l in proc.stderr.splitlines() if l.strip()]
    assert proc.returncode == 0 and len(lines) == 1 and "warning: " in lines[0] and "no checksums" in lines[0], lines


def edited_state(ckpt, edit):
    state = json.loads((ckpt / "state.json").read_text())
    edit(state)
    (ckpt / "state.json").write_text(json.dumps(state))


STATE_FORGERIES = {  # name: (the edit of state.json, the refusal's words)
    "step edited (600 -> 700)": (lambda s: s.update(step=s["step"] + 100), "but its sha256 map step"),
    "key sha256 renamed": (lambda s: s.update(sha257=s.pop("sha256")), "sha256 map under 'sha257'"),
    "map removed, format_version kept": (lambda s: s.pop("sha256"), "has no sha256 map"),
    "map and format_version renamed": (lambda s: s.update(sha257=s.pop("sha256"), format_versioN=s.pop("format_version", 2)),
                                       "sha256 map under 'sha257'"),
    # the version before keeps keys it does not know: resuming a checkpoint of this version, it writes the stale map
    "a stale map of an earlier step": (lambda s: s["sha256"].update(step=s["sha256"]["step"] - 100), "delete its 'sha256'"),
}


@pytest.mark.parametrize("case", list(STATE_FORGERIES))
def test_a_state_json_whose_map_disagrees_or_is_gone_is_refused_by_resume_export_and_eval(tmp_path, base, case):
    """Before: a map whose step differed read as a legacy checkpoint, so flipping state.json's step resumed with the
    "no checksums" warning at the wrong step and moma-export wrote a bundle claiming it; renaming the key disabled
    the checks. Now one line, exit 2, from moma-train --resume, moma-export and moma-eval."""
    edit, words = STATE_FORGERIES[case]
    out = copy_of(base, tmp_path)
    edited_state(out / "checkpoint", edit)
    with pytest.raises(checkpoint.Damaged, match=re.escape(words)):
        trainer(out, resume=True)
    for proc in (run_cli("moma-train", *TRAIN, "--out", out, "--resume"),
                 run_cli("moma-export", out, "--out", tmp_path / "bundle"),
                 run_cli("moma-eval", out, "--coverage-omegas", "2", "--eum-omegas", "2", "--episodes", "1")):
        assert proc.returncode == 2, proc.stderr
        assert_one_line_error(proc, words)
    assert not (tmp_path / "bundle").exists()


@pytest.mark.parametrize("setting,value", [("max_episode_steps", 61), ("eval_weights", 4), ("utility_weights", 4),
                                           ("eval_episodes", 2)])
def test_resume_refuses_changed_evaluation_settings_with_one_line(tmp_path, base, setting, value):
    """Before: --resume took another --max-episode-steps or evaluation protocol silently (config.json kept the old
    values, metrics rows mixed protocols)."""
    out = copy_of(base, tmp_path)
    files = lambda: sorted(p.name for p in out.iterdir() if p.name != ".run.lock")
    before = files()
    with pytest.raises(MomaError, match=f"started with {setting}={RUN[setting]!r}, not {value!r}"):
        trainer(out, resume=True, **{setting: value})
    from moma_ac.cli.common import FLAG_NAMES
    flag = FLAG_NAMES.get(setting, "--" + setting.replace("_", "-"))  # the flag moma-train lists for the field
    args = [a for i, a in enumerate(TRAIN) if a != flag and (i == 0 or TRAIN[i - 1] != flag)] + [flag, str(value)]
    proc = run_cli("moma-train", *args, "--out", out, "--resume")
    assert proc.returncode == 2
    assert_one_line_error(proc, f"{setting}=")
    assert files() == before


@pytest.mark.parametrize("key,value", [("n_updates", "5"), ("episode", "3"), ("wall_s", "x"), ("rows", "abc"),
                                       ("rows", [1]), ("last_ckpt_step", 1.5), ("np_rng", []), ("optimizers", None)])
def test_a_state_json_with_wrong_types_and_recomputed_checksums_is_one_line(tmp_path, base, key, value):
    """Before: a consistently edited state.json (its sha256 recomputed) with a string n_updates or rows "abc" gave a
    traceback from the resume or the export; now one line naming the field, exit 2."""
    out = copy_of(base, tmp_path)

    def edit(state):
        state[key] = value
        state["sha256"]["state.json"] = checkpoint.state_digest(state)
    edited_state(out / "checkpoint", edit)
    with pytest.raises(checkpoint.Damaged, match=f"field {key}"):
        trainer(out, resume=True)
    for proc in (run_cli("moma-train", *TRAIN, "--out", out, "--resume"),
                 run_cli("moma-export", out, "--out", tmp_path / "bundle")):
        assert proc.returncode == 2, proc.stderr
        assert_one_line_error(proc, f"field {key}")


# --- a full disk -------------------------------------------------------------------------------------------------

@pytest.fixture
def small_disk(tmp_path):
    """A 64 KiB tmpfs (root only): a checkpoint does not fit."""
    mnt = tmp_path / "disk"
    mnt.mkdir()
    if subprocess.run(["mount", "-t", "tmpfs", "-o", "size=64k", "tmpfs", str(mnt)], capture_output=True).returncode:
        pytest.skip("cannot mount a tmpfs here (not root?): test_a_failed_write_keeps_the_last_checkpoint covers it")
    yield mnt
    subprocess.run(["umount", "-l", str(mnt)], check=True)


def test_a_full_disk_is_one_line_naming_the_file_and_enospc_and_leaves_no_temp_files(small_disk):
    out = small_disk / "run"
    proc = run_cli("moma-train", *TRAIN, "--out", out)
    assert proc.returncode == 2
    assert_one_line_error(proc, "ENOSPC")
    assert "cannot write" in proc.stderr and str(out) in proc.stderr and "No space left on device" in proc.stderr
    assert not list(out.glob(".*.tmp")) and not (out / "checkpoint").exists()


def test_a_failed_write_keeps_the_last_checkpoint_and_the_run_resumes(tmp_path, whole, monkeypatch):
    """ENOSPC in the middle of a checkpoint (the disk filled between two): one MomaError naming the file and the
    errno, the temp directory gone, the previous checkpoint in place; freed, the run resumes and ends alike."""
    import errno
    full, steps = whole
    out = tmp_path / "run"
    t, real = trainer(out), checkpoint._write_file

    def full_disk(path, data):
        if path.name == "model.safetensors" and t.state["step"] == steps[1]:
            raise OSError(errno.ENOSPC, "No space left on device")
        real(path, data)
    monkeypatch.setattr(checkpoint, "_write_file", full_disk)
    with pytest.raises(MomaError, match=r"cannot write '.*/\.checkpoint\..*\.tmp/model\.safetensors': No space left "
                                        r"on device \(ENOSPC\)"):
        t.train()
    assert layout(out) == (True, False, 0)
    monkeypatch.setattr(checkpoint, "_write_file", real)
    run, said = resumed(out)
    assert run.state["step"] == steps[0] and not said
    run.train()
    assert_ended_alike(full, run, out / "metrics.json")


def test_a_diverged_run_keeps_its_last_good_checkpoint(tmp_path, base):
    out = copy_of(base, tmp_path)
    t, _ = resumed(out)
    before = (out / "checkpoint" / "model.safetensors").read_bytes()
    with torch.no_grad():
        next(t.algo.actor.parameters()).view(-1)[0] = float("nan")
    with pytest.raises(MomaError, match=r"\(not finite\): training diverged; the last checkpoint .* is kept"):
        t.save_checkpoint()
    assert (out / "checkpoint" / "model.safetensors").read_bytes() == before and layout(out) == (True, False, 0)


def test_a_buffer_that_wrapped_resumes_into_a_larger_one_oldest_first_without_empty_rows():
    """A run resumed with more --steps gets a larger buffer: the saved one wrapped at its capacity, so its rows
    are laid out from its position on. Loaded as they lay, the next row overwrote an old one while an empty
    (all-zero) row joined the sampled range (omega 0: off the simplex, and the checkpoint then refused)."""
    from moma_ac.core.buffer import ReplayBuffer
    small = ReplayBuffer(5, 1, 2, 1, 2)
    for t in range(7):  # rows 2..6 kept, 5 and 6 where 0 and 1 were
        small.add(np.full(2, t), np.zeros(1), np.full(2, t), np.full(2, t), False, np.array([1.0, 0.0]))
    large = ReplayBuffer(10, 1, 2, 1, 2)
    large.load_state_dict(small.state_dict())
    large.add(np.full(2, 7), np.zeros(1), np.full(2, 7), np.full(2, 7), False, np.array([0.0, 1.0]))
    assert large.size == 6 and large.reward[:6, 0].tolist() == [2, 3, 4, 5, 6, 7]
    assert not ReplayBuffer.implausible(large.state_dict())
    same = ReplayBuffer(5, 1, 2, 1, 2)  # the same capacity: exactly as it was (a bit-for-bit resume)
    same.load_state_dict(small.state_dict())
    assert same.pos == small.pos and np.array_equal(same.reward, small.reward)
