"""The agent host's install (issue 41): `pip install "./training[agent]"` into a fresh virtualenv gives a
process that loads, verifies and runs a shipped bundle's team, in numpy and in onnxruntime, with neither torch
nor MuJoCo installed; and verifies signatures there (issue 37: cryptography is in the base install, the shipped
key is package data): the shipped bundle against the shipped key, a bundle signed with another key against its
.pub, and refuses a changed one."""
import json
import shutil
import subprocess
import sys

from conftest import REPO

RUN_TEAM = """
import importlib.util, sys
import numpy as np
import moma_ac
from moma_ac.deploy.onnx_agent import OnnxAgent
missing = [m for m in ("torch", "mujoco", "gymnasium", "ray") if importlib.util.find_spec(m) is not None]
assert not missing, f"installed but not needed on an agent host: {missing}"
bundle = sys.argv[1]
team = moma_ac.load_team(bundle)
rng = np.random.default_rng(0)
for i, agent in enumerate(team):
    obs = rng.normal(size=agent.spec.obs_dim).astype(np.float32)
    a = agent(obs, [0.8, 0.2])
    b = OnnxAgent(f"{bundle}/agent_{i}.onnx").step(obs, [0.8, 0.2])
    assert a.shape == (agent.spec.act_dim,) and np.abs(a - b).max() < 1e-5, (a, b)
    print(f"agent {i}: {agent.spec.name} action {np.round(a, 3).tolist()}")
print("team ran without torch and MuJoCo")
from moma_ac.deploy import bundle as bundles, signing
from moma_ac.deploy.signing import SignatureError
shipped, public = sys.argv[2], sys.argv[3]
assert len(moma_ac.load_team(shipped, trusted_keys=signing.shipped_keys())) == 2
assert len(moma_ac.load_team(bundle, trusted_keys=signing.load_trusted_keys(public))) == 2
for refused in (signing.shipped_keys(), signing.default_trust()):  # signed by another key / changed since
    try:
        moma_ac.load_team(bundle if refused.required else sys.argv[4], trusted_keys=refused)
    except SignatureError as e:
        print("refused:", e)
    else:
        raise AssertionError("accepted")
print("signatures verified without torch")
"""


def test_the_agent_extra_runs_a_bundle_without_torch_or_mujoco(tmp_path):
    shutil.copytree(REPO / "training", tmp_path / "src", ignore=shutil.ignore_patterns("*.egg-info", "build", "__pycache__"))
    subprocess.run([sys.executable, "-m", "venv", str(tmp_path / "venv")], check=True, timeout=120)
    py = tmp_path / "venv" / "bin" / "python"
    install = subprocess.run([str(py), "-m", "pip", "install", "-q", f"{tmp_path / 'src'}[agent]"],
                             capture_output=True, text=True, timeout=600)
    assert install.returncode == 0, install.stdout[-2000:] + install.stderr[-2000:]
    freeze = subprocess.run([str(py), "-m", "pip", "freeze"], capture_output=True, text=True, check=True).stdout
    assert "torch" not in freeze and "mujoco" not in freeze, freeze
    from moma_ac.core.onnx_export import export_bundle  # here, where torch is: the agent host gets the files
    bundle = tmp_path / "bundle"
    shutil.copytree(REPO / "bundles" / "HalfCheetah-2x3", bundle)
    export_bundle(bundle)
    from moma_ac.deploy import bundle as bundles, signing
    private, public = signing.write_key_pair(tmp_path / "keys", "lab")
    bundles.sign(bundle, private)  # after the ONNX files: the signature covers them
    changed = shutil.copytree(REPO / "bundles" / "HalfCheetah-2x3", tmp_path / "changed")
    manifest = json.loads((changed / "manifest.json").read_text())
    manifest["agents"][0]["observation_clip"][0][0] = -1.0
    (changed / "manifest.json").write_text(json.dumps(manifest))
    run = subprocess.run([str(py), "-c", RUN_TEAM, str(bundle), str(REPO / "bundles" / "HalfCheetah-2x3"), str(public),
                          str(changed)], cwd=tmp_path,
                         capture_output=True, text=True, timeout=120)
    print(freeze, run.stdout)
    assert run.returncode == 0, run.stderr[-3000:]
    assert "team ran without torch and MuJoCo" in run.stdout
    assert "signatures verified without torch" in run.stdout and run.stdout.count("refused:") == 2
