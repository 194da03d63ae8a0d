"""The public API (`import moma_ac`): the README's Python example runs as written, every advertised name
resolves, and importing the package pulls in neither torch nor MuJoCo (names load on first use)."""
import re
import subprocess
import sys

import moma_ac
from conftest import REPO


def readme_python_blocks() -> list[str]:
    return re.findall(r"```python\n(.*?)```", (REPO / "README.md").read_text(), flags=re.S)


def test_the_readmes_python_example_runs_as_written():
    blocks = [b for b in readme_python_blocks() if "import moma_ac" in b]
    assert blocks, "the README shows no Python example of the API"
    for block in blocks:
        proc = subprocess.run([sys.executable, "-c", block], cwd=REPO, capture_output=True, text=True, timeout=300)
        assert proc.returncode == 0, proc.stderr
        # the example prints each agent's vector reward: two objectives per agent, finite
        rewards = dict(re.findall(r"'(agent_\d)': array\(\[([^\]]*)\]\)", proc.stdout))
        assert sorted(rewards) == ["agent_0", "agent_1"], proc.stdout
        assert all(len([float(v) for v in r.split(",")]) == 2 for r in rewards.values()), proc.stdout


def test_every_public_name_resolves_and_is_documented():
    for name in moma_ac.__all__:
        value = getattr(moma_ac, name)
        assert value is not None
        if callable(value):
            assert value.__doc__ and not value.__doc__.startswith(name + "("), f"{name} has no docstring"
    assert set(dir(moma_ac)) >= set(moma_ac.__all__)
    try:
        moma_ac.no_such_name
    except AttributeError as e:
        assert "no_such_name" in str(e)
    else:
        raise AssertionError("an unknown name did not raise AttributeError")


def test_import_moma_ac_loads_no_torch_and_no_mujoco():
    code = "import sys, moma_ac, moma_ac.deploy; print(sorted(m for m in ('torch', 'mujoco') if m in sys.modules))"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
    assert out.strip() == "[]", out
