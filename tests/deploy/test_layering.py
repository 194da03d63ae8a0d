"""The library's layers (issue 41): imports run one way, cli -> studies -> core -> deploy -> util, including
imports inside functions; ROS packages reach moma_ac only through its public API, deploy and util; and deploy
runs a bundle's team in a process where torch and MuJoCo cannot be imported."""
import ast
import subprocess
import sys

import pytest

from conftest import REPO

PKG = REPO / "training" / "moma_ac"
ORDER = ["util", "deploy", "core", "studies", "cli"]  # each layer may import the layers before it


def moma_imports(path):
    """(line, imported module) of every moma_ac import in a file, at any depth."""
    for node in ast.walk(ast.parse(path.read_text(), str(path))):
        if isinstance(node, ast.ImportFrom) and node.module and node.module.split(".")[0] == "moma_ac":
            if node.module == "moma_ac":  # `from moma_ac import x`: x is a subpackage or a public name
                yield from ((node.lineno, f"moma_ac.{a.name}") for a in node.names)
            else:
                yield node.lineno, node.module
        elif isinstance(node, ast.Import):
            yield from ((node.lineno, a.name) for a in node.names if a.name.split(".")[0] == "moma_ac")


def layer_of(module: str) -> str | None:
    parts = module.split(".")
    return parts[1] if len(parts) > 1 and parts[1] in ORDER else None


def test_imports_run_one_way():
    wrong = []
    for path in sorted(PKG.rglob("*.py")):
        own = layer_of(".".join(path.relative_to(PKG.parent).with_suffix("").parts))
        if own is None:
            continue  # moma_ac/__init__.py: the public API, which names every layer lazily
        for line, module in moma_imports(path):
            used = layer_of(module)
            if used is None or ORDER.index(used) > ORDER.index(own):
                wrong.append(f"{path.relative_to(REPO)}:{line} ({own}) imports {module}")
    assert not wrong, "imports against the layers' direction:\n" + "\n".join(wrong)


def test_ros_packages_use_only_the_public_api_deploy_and_util():
    wrong = []
    for path in sorted((REPO / "ros_ws" / "src").rglob("*.py")):
        for line, module in moma_imports(path):
            import moma_ac
            public = module == "moma_ac" or (module.startswith("moma_ac.") and module.split(".")[1] in moma_ac.__all__)
            if not (public or layer_of(module) in ("deploy", "util")):
                wrong.append(f"{path.relative_to(REPO)}:{line} imports {module}")
    assert not wrong, "ROS packages reaching into core/studies/cli:\n" + "\n".join(wrong)


BLOCKED_RUN = """
import importlib.abc, sys
class Block(importlib.abc.MetaPathFinder):
    def find_spec(self, name, path=None, target=None):
        if name.split(".")[0] in ("torch", "mujoco", "gymnasium", "gymnasium_robotics", "mo_gymnasium"):
            raise ImportError(f"{name} is blocked in this test")
sys.meta_path.insert(0, Block())
import pkgutil, importlib, numpy as np, moma_ac.deploy
for m in pkgutil.walk_packages(moma_ac.deploy.__path__, "moma_ac.deploy."):
    importlib.import_module(m.name)
team = moma_ac.load_team(sys.argv[1])
rng = np.random.default_rng(0)
acts = [agent(rng.normal(size=agent.spec.obs_dim), [0.5, 0.5]) for agent in team]
assert all(np.isfinite(a).all() and a.shape == (agent.spec.act_dim,) for a, agent in zip(acts, team))
print("ok", len(team))
"""


@pytest.mark.parametrize("bundle", ["HalfCheetah-2x3", "Hopper-3x1"])
def test_deploy_runs_a_team_with_torch_and_mujoco_blocked(bundle):
    proc = subprocess.run([sys.executable, "-c", BLOCKED_RUN, str(REPO / "bundles" / bundle)],
                          capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0 and proc.stdout.startswith("ok"), proc.stderr[-2000:]
