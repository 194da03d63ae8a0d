"""Resume capsules (moma_ac.studies.capsule, moma-capsule): a run packed, its directory lost (a fresh checkout),
unpacked and resumed must end bit for bit like the run never interrupted, a plain run and a Ray sweep of the
outer loop alike; a capsule the simulation does not reproduce is refused unless --allow-inexact (then recorded),
and a checkpoint without reset seeds or a missing directory gets one clear message."""
import json
import shutil
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from interrupted import assert_ended_alike, kill_after_checkpoints
from moma_ac.studies import capsule
from moma_ac.core.algos import make_config
from moma_ac.cli.capsule import main as capsule_main
from moma_ac.util.errors import MomaError
from moma_ac.core.training import RunConfig, Trainer

CFG = make_config("moma-td3", learning_starts=100, batch_size=32, hidden=(32, 32))
COMMON = dict(seed=3, steps=600, eval_every_episodes=4, eval_weights=3, utility_weights=3, eval_episodes=1,
              task="Hopper-3x1", max_episode_steps=60, checkpoint_every=100, threads=1)


def interrupted_run(out, monkeypatch) -> int:
    """A run killed mid-episode after its 2nd checkpoint (as a session's end kills it); its checkpoint's step."""
    step = kill_after_checkpoints(Trainer(RunConfig(out=str(out), **COMMON), CFG, progress=False), monkeypatch)
    assert 0 < step < COMMON["steps"]
    return step


def test_a_run_resumed_from_its_capsule_after_losing_its_directory_ends_like_the_uninterrupted_run(tmp_path, capsys, monkeypatch):
    whole = Trainer(RunConfig(out=str(tmp_path / "whole"), **COMMON), CFG, progress=False)
    whole.train()
    runs, caps = tmp_path / "runs", tmp_path / "capsules"
    step = interrupted_run(runs / "hop", monkeypatch)
    assert capsule.checkpoints_under(runs) == [runs / "hop"]
    assert capsule_main(["pack", str(runs), str(caps)]) == 0
    assert f"packed hop: step {step}," in capsys.readouterr().out
    ckpt_bytes = (runs / "hop" / "checkpoint" / "buffer.npz").stat().st_size
    assert (caps / "hop" / "replay.npz").stat().st_size < ckpt_bytes / 3  # actions and omegas, not the buffer

    shutil.rmtree(runs)  # the fresh checkout: only the committed capsule is left
    assert capsule_main(["unpack", str(caps), str(runs)]) == 0
    resumed = Trainer(RunConfig(out=str(runs / "hop"), **COMMON), CFG, resume=True, progress=False)
    assert resumed.state["step"] == step
    resumed.train()
    assert_ended_alike(whole, resumed, runs / "hop" / "metrics.json")

    # unpacking again keeps the run that is there, also where a kill left its checkpoint aside (it may be newer
    # than the capsule: the resume moves it back); packing after it finished removes its capsule
    assert capsule_main(["unpack", str(caps), str(runs)]) == 0
    assert "kept hop" in capsys.readouterr().out
    (runs / "hop" / "checkpoint").rename(runs / "hop" / ".checkpoint.old")
    assert capsule_main(["unpack", str(caps), str(runs)]) == 0
    assert "kept hop" in capsys.readouterr().out and not (runs / "hop" / "checkpoint").exists()
    (runs / "hop" / ".checkpoint.old").rename(runs / "hop" / "checkpoint")
    assert capsule_main(["pack", str(runs), str(caps)]) == 0
    assert "removed the capsule of hop" in capsys.readouterr().out and capsule.capsules_under(caps) == []


def test_unpack_keeps_a_run_a_trainer_started_beside_it(tmp_path, monkeypatch, capsys):
    """A trainer that started the run afresh (no checkpoint yet) holds it: unpack leaves it to that trainer."""
    from processes import Holder

    runs, caps = tmp_path / "runs", tmp_path / "caps"
    interrupted_run(runs / "hop", monkeypatch)
    capsule_main(["pack", str(runs), str(caps)])
    shutil.rmtree(runs)
    holder = Holder(runs / "hop")
    try:
        assert capsule_main(["unpack", str(caps), str(runs)]) == 0
        assert f"kept hop: run directory '{runs / 'hop'}' is in use by another process (pid {holder.proc.pid}" \
            in capsys.readouterr().out
        assert not (runs / "hop" / "checkpoint").exists()
    finally:
        holder.stop()
    assert capsule_main(["unpack", str(caps), str(runs)]) == 0
    assert "unpacked hop" in capsys.readouterr().out and (runs / "hop" / "checkpoint" / "state.json").is_file()


def test_a_capsule_whose_actions_do_not_replay_to_its_buffer_is_refused_unless_inexact_is_allowed(tmp_path, monkeypatch, capsys):
    runs, caps = tmp_path / "runs", tmp_path / "caps"
    interrupted_run(runs / "hop", monkeypatch)
    capsule_main(["pack", str(runs), str(caps)])
    with np.load(caps / "hop" / "replay.npz") as z:
        actions, w = z["actions"].copy(), z["w"]
    row = 150 + int(np.argmax(np.abs(actions[150:, 0, 0]) < 0.9))  # an unclipped action after learning starts
    actions[row, 0, 0] += 1e-3  # as a simulation that differs in one step would see it
    np.savez_compressed(caps / "hop" / "replay.npz", actions=actions, w=w)
    fresh = tmp_path / "fresh"
    with pytest.raises(MomaError, match=r"does not reproduce the replay buffer \(fields .*reward, next_obs.*--allow-inexact"):
        capsule_main(["unpack", str(caps), str(fresh)])
    assert not (fresh / "hop" / "checkpoint").exists()
    # --allow-inexact: resumed on the replayed transitions (valid off-policy data), and the run's state says so
    assert capsule_main(["unpack", "--allow-inexact", str(caps), str(fresh)]) == 0
    assert "inexactly: fields" in capsys.readouterr().out
    state = json.loads((fresh / "hop" / "checkpoint" / "state.json").read_text())
    assert state["inexact_resumes"][0]["step"] == state["step"]
    assert {"reward", "next_obs"} <= set(state["inexact_resumes"][0]["fields"])
    resumed = Trainer(RunConfig(out=str(fresh / "hop"), **COMMON), CFG, resume=True, progress=False)
    assert resumed.buffer.size == state["step"]


def test_pack_refuses_a_checkpoint_without_reset_seeds_with_one_line_and_exit_2(tmp_path, monkeypatch):
    interrupted_run(tmp_path / "runs" / "old", monkeypatch)
    state_path = tmp_path / "runs" / "old" / "checkpoint" / "state.json"
    state = json.loads(state_path.read_text())
    del state["reset_seeds"], state["sha256"], state["format_version"]  # written before seeds (and checksums)
    state_path.write_text(json.dumps(state))
    with pytest.raises(MomaError, match="does not record every episode's reset seed"):
        capsule.pack(tmp_path / "runs" / "old", tmp_path / "cap")
    assert not (tmp_path / "cap").exists()
    proc = subprocess.run([sys.executable, "-m", "moma_ac.cli.capsule", "pack", str(tmp_path / "runs"), str(tmp_path / "cap")],
                          capture_output=True, text=True, timeout=120)
    assert proc.returncode == 2 and proc.stderr.startswith("moma-capsule: error:") and "reset seed" in proc.stderr, proc.stderr
    assert proc.stderr.count("\n") == 1 and not (tmp_path / "cap").exists()
    for command in (["pack", str(tmp_path / "typo"), str(tmp_path / "cap")], ["unpack", str(tmp_path / "typo"), str(tmp_path)]):
        with pytest.raises(MomaError, match="typo' is not a directory"):
            capsule_main(command)
    proc = subprocess.run([sys.executable, "-m", "moma_ac.cli.capsule", "pack", str(tmp_path / "runs"), str(tmp_path / "cap")],
                          capture_output=True, text=True, timeout=120)
    assert proc.returncode == 2 and proc.stderr.count("\n") == 1, proc.stderr
    assert proc.stderr.startswith("moma-capsule: error:") and "reset seed" in proc.stderr


def test_an_outer_loop_members_scalar_buffer_replays_with_its_grid_omega(tmp_path):
    """Outer-loop members store omega_k . r: the capsule takes omega_k from the outer run's grid."""
    grid = [[0.0, 1.0], [0.75, 0.25]]
    (tmp_path / "outer").mkdir()
    (tmp_path / "outer" / "config.json").write_text(json.dumps({"grid": grid}))
    member = Trainer(RunConfig(out=str(tmp_path / "outer" / "omega_1"), **{**COMMON, "steps": 200}), CFG,
                     progress=False, fixed_omega=np.array(grid[1]))
    member.train()
    assert capsule.checkpoints_under(tmp_path) == [tmp_path / "outer" / "omega_1"]  # finished, but its outer run is not
    m = capsule.pack(tmp_path / "outer" / "omega_1", tmp_path / "cap")  # verify=True replays it
    assert m["fixed_omega"] == grid[1] and m["shapes"]["reward"] == [1]


def test_pack_reads_one_whole_checkpoint_while_the_run_replaces_it(tmp_path, monkeypatch):
    """A running run renames a new checkpoint into place mid-read: pack notices and reads again."""
    from moma_ac.util.io import new_temp_dir, replace_dir

    interrupted_run(tmp_path / "run", monkeypatch)
    ckpt, real_load, swaps, loads = tmp_path / "run" / "checkpoint", np.load, [], []

    def load_while_replaced(*args, **kw):
        loads.append(args[0])
        if not swaps:  # the run writes its next checkpoint during the first read
            tmp = new_temp_dir(ckpt)
            for f in ckpt.iterdir():
                shutil.copyfile(f, tmp / f.name)
            replace_dir(tmp, ckpt)
            swaps.append(1)
        return real_load(*args, **kw)
    monkeypatch.setattr(capsule.np, "load", load_while_replaced)
    capsule.pack(tmp_path / "run", tmp_path / "cap", verify=False)
    monkeypatch.setattr(capsule.np, "load", real_load)
    assert swaps == [1] and len(loads) == 2  # the read that saw the swap was thrown away
    capsule.rebuild(tmp_path / "cap", progress=False)  # digests hold: one checkpoint's files


def test_a_killed_outer_loop_sweep_resumed_from_capsules_in_a_fresh_tree_ends_like_the_uninterrupted_sweep(tmp_path):
    """The paper study's path (results/paper-study/run.sh): a Ray sweep killed mid-member, its capsules packed,
    its tree deleted, unpacked and the sweep rerun: every row of the outer run and of each member as if never
    stopped (the finished member is rebuilt too: the outer loop reloads it for its point)."""
    from conftest import BIN, run_cli
    from processes import kill_session

    sweep = ["--tasks", "Hopper-3x1", "--algos", "outer-td3", "--grid-size", "2", "--seeds", "1", "--steps", "1200",
             "--checkpoint-every", "150", "--learning-starts", "100", "--batch-size", "32", "--hidden", "32", "32",
             "--coverage-omegas", "3", "--eum-omegas", "3", "--eval-episodes", "1", "--max-episode-steps", "60",
             "--cpus", "1", "--threads", "1", "--no-progress"]
    whole, cut, caps = tmp_path / "whole", tmp_path / "cut", tmp_path / "caps"
    assert run_cli("moma-sweep", *sweep, "--out", whole, timeout=300).returncode == 0
    proc = subprocess.Popen([str(BIN / "moma-sweep"), *sweep, "--out", str(cut)], stdout=subprocess.DEVNULL,
                            stderr=subprocess.DEVNULL, start_new_session=True)
    second = cut / "Hopper-3x1" / "outer-td3" / "seed_0" / "omega_1" / "checkpoint" / "state.json"
    try:
        deadline = time.monotonic() + 240
        while not second.exists() and time.monotonic() < deadline:
            time.sleep(0.05)
    finally:
        kill_session(proc.pid)
        proc.wait(timeout=10)
    assert second.exists() and not (cut / "Hopper-3x1" / "outer-td3" / "seed_0" / "done.json").exists()
    assert run_cli("moma-capsule", "pack", cut, caps, timeout=120).returncode == 0
    shutil.rmtree(cut)
    assert run_cli("moma-capsule", "unpack", caps, cut, timeout=120).returncode == 0
    assert run_cli("moma-sweep", *sweep, "--out", cut, timeout=300).returncode == 0
    strip = lambda p: [{k: v for k, v in r.items() if k != "wall_s"} for r in json.loads(p.read_text())]
    for run in ("", "omega_0", "omega_1"):
        rel = Path("Hopper-3x1", "outer-td3", "seed_0", run, "metrics.json")
        assert strip(cut / rel) == strip(whole / rel), run


def test_a_capsule_packed_before_checksums_unpacks_with_one_warning_and_a_damaged_one_is_refused(tmp_path, monkeypatch):
    """The studies' committed capsules were packed before checkpoints carried checksums (their state.json has no
    sha256 map): one warning, and the run resumes bit for bit. A capsule whose networks changed after packing is
    refused (their sha256 is the checkpoint's)."""
    import warnings

    from moma_ac.util import errors
    MomaWarning = getattr(errors, "MomaWarning", UserWarning)  # (runs on the version before, and fails)
    whole = Trainer(RunConfig(out=str(tmp_path / "whole"), **COMMON), CFG, progress=False)
    whole.train()
    runs, caps = tmp_path / "runs", tmp_path / "caps"
    interrupted_run(runs / "hop", monkeypatch)
    capsule.pack(runs / "hop", caps / "hop")
    good = caps / "hop" / "model.safetensors"
    shutil.copytree(caps / "hop", tmp_path / "damaged" / "hop")
    data = bytearray((tmp_path / "damaged" / "hop" / "model.safetensors").read_bytes())
    data[len(data) // 2] ^= 0xFF
    (tmp_path / "damaged" / "hop" / "model.safetensors").write_bytes(bytes(data))
    with pytest.raises(MomaError, match="model.safetensors does not match its sha256"):
        capsule.unpack(tmp_path / "damaged" / "hop", tmp_path / "elsewhere" / "hop", progress=False)
    assert not (tmp_path / "elsewhere" / "hop" / "checkpoint").exists() and good.is_file()

    state = json.loads((caps / "hop" / "state.json").read_text())
    del state["sha256"], state["format_version"]  # as packed by the version before
    (caps / "hop" / "state.json").write_text(json.dumps(state))
    shutil.rmtree(runs)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        capsule.unpack(caps / "hop", runs / "hop", progress=False)
        resumed = Trainer(RunConfig(out=str(runs / "hop"), **COMMON), CFG, resume=True, progress=False)
    said = [str(w.message) for w in caught if issubclass(w.category, MomaWarning)]
    assert len(said) == 1 and "no checksum of its networks" in said[0], said  # the unpacked checkpoint has them
    resumed.train()
    assert_ended_alike(whole, resumed, runs / "hop" / "metrics.json")
