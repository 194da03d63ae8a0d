"""Signed bundles and weights (issue 37 item 1): with trusted keys a loader accepts only a manifest signed by one of
them; the signature covers every agent's index and file sha256, so weights made by anyone (a manifest carrying the
sha256 of its own bytes) and agent 1's file relabelled as agent 0's are refused, with one SignatureError each."""
import json
import os
import shutil

import pytest

from conftest import REPO
from moma_ac.deploy import bundle, signing
from moma_ac.deploy.bundle import BundleError
from moma_ac.deploy.signing import SignatureError

SHIPPED = REPO / "bundles"


@pytest.fixture
def hc(tmp_path):
    """A copy of the shipped HalfCheetah-2x3 bundle (signed by the shipped key)."""
    return shutil.copytree(SHIPPED / "HalfCheetah-2x3", tmp_path / "hc")


@pytest.fixture
def other_key(tmp_path):
    return signing.write_key_pair(tmp_path / "keys", "other")


def _edit(path, change):
    m = json.loads((path / "manifest.json").read_text())
    change(m)
    (path / "manifest.json").write_text(json.dumps(m))


def _unsigned(path):
    _edit(path, lambda m: m.pop("signature"))
    return path


@pytest.mark.parametrize("name", ["HalfCheetah-2x3", "Hopper-3x1", "Walker2d-2x3"])
def test_the_shipped_bundles_verify_against_the_shipped_key(name):
    team = bundle.load_team(SHIPPED / name, trusted_keys=signing.shipped_keys())
    assert len(team) == len(json.loads((SHIPPED / name / "manifest.json").read_text())["agents"])
    assert bundle.read_manifest(SHIPPED / name)["signature"]["key_id"] in signing.shipped_keys().keys


def test_unsigned_and_foreign_signatures_are_refused_when_keys_are_trusted(hc, other_key, tmp_path):
    trusted = signing.shipped_keys()
    bundle.sign(hc, other_key[0])
    with pytest.raises(SignatureError, match="signed by key .* not one of the trusted"):
        bundle.load_agent(hc, 0, trusted_keys=trusted)
    with pytest.raises(SignatureError, match="unsigned"):
        bundle.load_team(_unsigned(hc), trusted_keys=trusted)
    bundle.load_team(hc)  # no trusted keys: nothing is checked (the library's default)
    bundle.sign(hc, other_key[0])
    assert len(bundle.load_team(hc, trusted_keys=signing.load_trusted_keys(other_key[1]))) == 2
    assert len(bundle.load_team(hc, trusted_keys=signing.load_trusted_keys(str(other_key[1].parent)))) == 2


def test_a_relabelled_file_or_a_changed_manifest_breaks_the_signature(hc):
    trusted = signing.shipped_keys()
    m = bundle.read_manifest(hc)
    # agent 1's file relabelled as agent 0's: the manifest made to match it no longer verifies
    shutil.copy(hc / "agent_1.safetensors", hc / "agent_0.safetensors")
    _edit(hc, lambda d: d["agents"][0].update(sha256=m["agents"][1]["sha256"]))
    bundle.load_agent(hc, 0)  # what the old loader accepted: self-consistent
    with pytest.raises(SignatureError, match="bad signature"):
        bundle.load_agent(hc, 0, trusted_keys=trusted)
    # anything a node runs is covered: the network, an observation clip
    _edit(hc, lambda d: d["agents"][0].update(sha256=m["agents"][0]["sha256"]))
    shutil.copy(SHIPPED / "HalfCheetah-2x3" / "agent_0.safetensors", hc / "agent_0.safetensors")
    bundle.load_agent(hc, 0, trusted_keys=trusted)
    _edit(hc, lambda d: d["agents"][0]["observation_clip"][0].__setitem__(0, -1.0))
    with pytest.raises(SignatureError, match="bad signature"):
        bundle.load_agent(hc, 0, trusted_keys=trusted)


def test_moma_evals_records_do_not_break_it(hc):
    """metrics and front are evaluation records (moma-eval rewrites them, nothing runs them): not signed."""
    bundle.record_metrics(hc, {"eum": 1.0}, [[1.0, 2.0]])
    assert len(bundle.load_team(hc, trusted_keys=signing.shipped_keys())) == 2


def test_weights_messages_verify_as_files_do(hc):
    """verify_weights_message: what a policy node calls on a PolicyWeights (manifest.json + one agent's file)."""
    trusted = signing.shipped_keys()
    manifest_json, files = bundle.weights_files(hc)
    m, agent = bundle.verify_weights_message(manifest_json, files[1], 1, "HalfCheetah-2x3", trusted)
    assert agent.index == 1 and m["signature"]["key_id"] in trusted.keys
    with pytest.raises(BundleError, match="sha256 does not match"):  # agent 1's file sent as agent 0's
        bundle.verify_weights_message(manifest_json, files[1], 0, trusted_keys=trusted)
    forged = json.loads(manifest_json)  # a manifest carrying the sha256 of its own bytes, relabelled
    forged["agents"][0]["sha256"] = bundle.sha256(files[1])
    bundle.verify_weights_message(json.dumps(forged), files[1], 0)  # accepted without trusted keys (the finding)
    with pytest.raises(SignatureError, match="bad signature"):
        bundle.verify_weights_message(json.dumps(forged), files[1], 0, trusted_keys=trusted)
    forged.pop("signature")
    with pytest.raises(SignatureError, match="unsigned"):
        bundle.verify_weights_message(json.dumps(forged), files[1], 0, trusted_keys=trusted)
    with pytest.raises(BundleError, match="trained for task"):
        bundle.verify_weights_message(manifest_json, files[0], 0, "Hopper-3x1", trusted)
    with pytest.raises(BundleError, match="more than the cap"):
        bundle.verify_weights_message(manifest_json, files[0] + b"\0" * 100, 0, max_bytes=len(files[0]))


def test_default_trust_checks_signed_bundles_and_passes_unsigned_ones(hc, tmp_path):
    """The nodes' default (trusted_keys ''): the shipped key, signatures not required, so an unsigned bundle of
    your own runs as the README says and a changed shipped one is refused."""
    assert signing.trust_from_parameter("none") is None
    default = signing.trust_from_parameter("")
    assert not default.required and set(default.keys) == set(signing.shipped_keys().keys)
    bundle.load_team(hc, trusted_keys=default)
    _edit(hc, lambda d: d.update(algorithm="moma-ddpg"))
    with pytest.raises(SignatureError, match="bad signature"):
        bundle.load_team(hc, trusted_keys=default)
    bundle.load_team(_unsigned(hc), trusted_keys=default)
    named = signing.trust_from_parameter(str(signing.SHIPPED_KEY))
    with pytest.raises(SignatureError, match="unsigned"):  # naming keys requires signatures
        bundle.load_team(hc, trusted_keys=named)


def test_key_files(tmp_path, other_key):
    private, public = other_key
    assert os.stat(private).st_mode & 0o777 == 0o600
    with pytest.raises(SignatureError, match="will not replace a key"):
        signing.write_key_pair(private.parent, "other")
    os.chmod(private, 0o644)
    with pytest.raises(signing.FileRefused, match="mode 0644"):
        signing.load_private_key(private)
    with pytest.raises(SignatureError, match="not a PEM public key"):
        signing.load_trusted_keys(private.parent / "other.key")  # the private file where a .pub belongs
    (tmp_path / "empty").mkdir()
    with pytest.raises(SignatureError, match="no public key"):
        signing.load_trusted_keys(tmp_path / "empty")
    with pytest.raises(SignatureError, match="does not exist"):
        signing.load_trusted_keys(tmp_path / "nope.pub")
