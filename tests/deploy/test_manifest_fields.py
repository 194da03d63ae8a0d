"""Bundle verification checks every manifest field the loaders read: a missing or ill-typed one is a BundleError
that names it (one line), never a KeyError or TypeError where it is first used (moma-eval's side:
tests/user/test_export_and_eval_keep_data.py)."""
import json
import shutil

import pytest

from conftest import REPO
from manifests import DELETE, edit_manifest
from moma_ac.deploy import bundle
from moma_ac.deploy.bundle import BundleError

CASES = [
    ("agents.0.observation", DELETE, "agents[0]: field observation is missing"),
    ("agents.2.observation", DELETE, "agents[2]: field observation is missing"),
    ("agents.1.observation_clip", DELETE, "agents[1]: field observation_clip is missing"),
    ("agents.0.actuated_joints", DELETE, "agents[0]: field actuated_joints is missing"),
    ("agents.0.actuated_joints", [], "agents[0]: field actuated_joints must be a non-empty list"),
    ("agents.0.name", DELETE, "agents[0]: field name is missing"),
    ("agents.0.act_dim", DELETE, "agents[0]: field act_dim is missing"),
    ("agents.0.act_dim", "1", "agents[0]: field act_dim must be a positive integer"),
    ("agents.0.act_dim", True, "agents[0]: field act_dim must be a positive integer"),
    ("agents.0.weights", DELETE, "agents[0]: field weights is missing"),
    ("agents.0.weights", "../Walker2d-2x3/agent_0.safetensors", "agents[0]: field weights must be a file name"),
    ("agents.0.sha256", DELETE, "agents[0]: field sha256 is missing"),
    ("agents.0.sha256", "abc", "agents[0]: field sha256 must be a sha256 hex digest"),
    ("agents.0.index", DELETE, "agents[0]: field index is missing"),
    ("agents.0.index", "0", "agents[0]: field index must be an integer"),
    ("agents.0.observation", [["thigh_joint", "torque"]], "agents[0]: field observation must be"),
    ("agents.0.observation", "thigh_joint", "agents[0]: field observation must be"),
    ("agents.0.observation_clip", [[0, 1]], "observation_clip has 1 entries"),
    ("agents.0.observation_clip", [["low", None]] * 8, "field observation_clip must be"),
    ("agents.1", "agent_1", "agents[1] is str, not an object"),
    ("agents", {}, "field agents must be a non-empty list"),
    ("agents", [], "field agents must be a non-empty list"),
    ("network.hidden", 256, "field network.hidden must be a list of positive integers"),
    ("network.hidden", [256, 0], "field network.hidden must be a list of positive integers"),
    ("network.input_obs_dim", DELETE, "field network.input_obs_dim is missing"),
    ("network", [], "field network must be an object"),
    ("omega_dim", "2", "field omega_dim must be a positive integer"),
    ("omega_dim", 3, "2 objectives, omega_dim 3"),
    ("objectives", "forward_velocity", "field objectives must be a non-empty list of strings"),
    ("control_dt", DELETE, "field control_dt is missing"),
    ("control_dt", 0, "field control_dt must be a positive number"),
    ("task_id", 7, "field task_id must be a non-empty string"),
    ("algorithm", None, "field algorithm must be a non-empty string"),
    ("task_id", DELETE, "missing fields task_id"),
]


@pytest.fixture
def hopper(tmp_path):
    dest = tmp_path / "Hopper-3x1"
    shutil.copytree(REPO / "bundles" / "Hopper-3x1", dest)
    return dest


@pytest.mark.parametrize("key,value,text", CASES, ids=[f"{k}={'DELETE' if v is DELETE else v!r}"[:60] for k, v, _ in CASES])
def test_a_bad_manifest_field_is_a_bundle_error_naming_it(hopper, key, value, text):
    path = hopper / "manifest.json"
    path.write_text(json.dumps(edit_manifest(json.loads(path.read_text()), key, value)))
    with pytest.raises(BundleError) as e:
        bundle.load_team(hopper)
    assert text in str(e.value) and "\n" not in str(e.value)


def test_the_shipped_bundles_pass_the_checks():
    for b in ("HalfCheetah-2x3", "Hopper-3x1", "Walker2d-2x3"):
        assert len(bundle.load_team(REPO / "bundles" / b)) == len(bundle.read_manifest(REPO / "bundles" / b)["agents"])
