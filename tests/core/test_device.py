"""`moma-train --device`: the device code path (packed replay copy sampled on the device, generator, modules
and batches moved there, CPU copies for evaluation) run on the CPU, where it must equal the plain path bit for
bit; and the choice refused with one line when the device is not there."""
import functools
import json
import os

import numpy as np
import torch

from conftest import run_cli
from moma_ac.core import device as devices, training
from moma_ac.core.algos import make_config
from moma_ac.core.buffer import ReplayBuffer
from moma_ac.core.training import RunConfig, Trainer


def filled(device_copy: bool, n: int = 300) -> ReplayBuffer:
    buf = ReplayBuffer(256, 2, 5, 3, 2, device="cpu", device_copy=device_copy)  # wraps around after 256
    rng = np.random.default_rng(0)
    for k in range(n):
        buf.add(rng.normal(size=(2, 5)), rng.uniform(-1, 1, (2, 3)), rng.normal(size=2), rng.normal(size=(2, 5)),
                k % 7 == 0, rng.dirichlet([1, 1]))
    return buf


def test_the_device_copy_samples_the_same_batches_as_the_numpy_buffer():
    plain, packed = filled(False), filled(True)
    assert packed.on_device is not None and plain.on_device is None
    for seed in range(3):
        a, b = plain.sample(64, np.random.default_rng(seed)), packed.sample(64, np.random.default_rng(seed))
        assert a.keys() == b.keys() and all(torch.equal(a[k], b[k]) for k in a)
    restored = ReplayBuffer(256, 2, 5, 3, 2, device="cpu", device_copy=True)
    restored.load_state_dict(plain.state_dict())  # a checkpoint fills the device copy too
    a, b = plain.sample(64, np.random.default_rng(9)), restored.sample(64, np.random.default_rng(9))
    assert all(torch.equal(a[k], b[k]) for k in a)


def test_training_through_the_device_path_on_cpu_equals_the_plain_run(tmp_path, monkeypatch):
    def run(name):
        cfg = RunConfig(task="HalfCheetah-2x3", steps=600, seed=3, out=str(tmp_path / name), device="cpu",
                        eval_every_episodes=2, eval_weights=3, utility_weights=3, eval_episodes=1, max_episode_steps=150)
        t = Trainer(cfg, make_config("moma-td3", learning_starts=150, batch_size=32, hidden=(32,)), progress=False)
        t.train()
        return t, json.loads((tmp_path / name / "metrics.json").read_text())

    plain, plain_rows = run("plain")
    monkeypatch.setattr(training, "ReplayBuffer", functools.partial(ReplayBuffer, device_copy=True))
    packed, packed_rows = run("packed")
    assert packed.buffer.on_device is not None
    strip = lambda rows: [{k: v for k, v in r.items() if k != "wall_s"} for r in rows]
    assert strip(plain_rows) == strip(packed_rows) and len(plain_rows) == 2
    for k, v in plain.algo.actor.state_dict().items():
        assert torch.equal(v, packed.algo.actor.state_dict()[k])
    assert json.loads((tmp_path / "plain" / "config.json").read_text())["device"] == "cpu"


def test_on_cpu_keeps_a_cpu_module():  # (its copy branch needs a GPU: untested here)
    net = torch.nn.Linear(3, 2)
    assert devices.on_cpu(net) is net


def test_a_device_that_is_not_there_is_refused_with_one_line(tmp_path):
    bad = run_cli("moma-train", "--device", "gpu", "--out", tmp_path / "bad")
    assert bad.returncode == 2 and "--device must be one of auto, cpu, cuda" in bad.stderr
    small = ["--steps", "200", "--eval-every-episodes", "1", "--coverage-omegas", "2", "--eum-omegas", "2",
             "--eval-episodes", "1", "--max-episode-steps", "100", "--learning-starts", "100", "--no-progress"]
    cuda = run_cli("moma-train", "--device", "cuda", *small, "--out", tmp_path / "cuda", timeout=300)
    if torch.cuda.is_available():  # where there is a GPU the same command trains on it
        assert cuda.returncode == 0, cuda.stderr[-2000:]
        assert json.loads((tmp_path / "cuda" / "config.json").read_text())["device"] == "cuda"
    else:
        assert cuda.returncode == 2 and "torch sees no CUDA device" in cuda.stderr
        assert len(cuda.stderr.strip().splitlines()) == 1 and not (tmp_path / "cuda").exists()


def test_bfloat16_without_bf16_hardware_warns_and_float32_does_not(tmp_path, monkeypatch):
    """bf16 on a CPU without AMX-BF16 / AVX512-BF16 is emulated (~100x slower, bench/update.py): said once, up
    front, so a 500k-step run is not started blind (the paper study's machines differ by session)."""
    import warnings

    import pytest
    cfg = lambda name: RunConfig(task="HalfCheetah-2x3", steps=10, out=str(tmp_path / name), device="cpu")
    monkeypatch.setattr(devices, "native_bfloat16", lambda device: False)
    with pytest.warns(UserWarning, match="bfloat16 on a cpu without bf16 hardware"):
        Trainer(cfg("bf16"), make_config("moma-td3", update_precision="bfloat16"), progress=False)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        Trainer(cfg("fp32"), make_config("moma-td3"), progress=False)
    monkeypatch.setattr(devices, "native_bfloat16", lambda device: True)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        Trainer(cfg("bf16-native"), make_config("moma-td3", update_precision="bfloat16"), progress=False)
    flags = open("/proc/cpuinfo").read().split() if os.path.exists("/proc/cpuinfo") else None
    monkeypatch.undo()
    if flags is not None:  # this machine's answer is its CPU flags
        assert devices.native_bfloat16(torch.device("cpu")) == bool({"amx_bf16", "avx512_bf16"} & set(flags))
