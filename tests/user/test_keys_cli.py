"""moma-keys and moma-export --sign (issue 37 item 1): a signing key pair, a bundle signed in place and verified
with its public key, a keystore from a bundle's agent count and one host's share; bad input is one line, exit 2."""
import json
import os
import shutil

import pytest

from conftest import REPO, run_cli
from moma_ac.deploy import auth, bundle, signing


def _one_line_error(proc, message):
    assert proc.returncode == 2 and message in proc.stderr and len(proc.stderr.strip().splitlines()) == 1, proc.stderr


def test_sign_a_bundle_with_a_new_key(tmp_path):
    made = run_cli("moma-keys", "sign-key", "--out", tmp_path / "keys", "--name", "lab")
    assert made.returncode == 0, made.stderr
    private, public = tmp_path / "keys" / "lab.key", tmp_path / "keys" / "lab.pub"
    assert os.stat(private).st_mode & 0o777 == 0o600 and public.is_file()
    hc = shutil.copytree(REPO / "bundles" / "HalfCheetah-2x3", tmp_path / "hc")
    signed = run_cli("moma-export", hc, "--sign", private)
    assert signed.returncode == 0, signed.stderr
    lab = signing.load_trusted_keys(public)
    assert json.loads((hc / "manifest.json").read_text())["signature"]["key_id"] in lab.keys
    assert len(bundle.load_team(hc, trusted_keys=lab)) == 2
    _one_line_error(run_cli("moma-keys", "sign-key", "--out", tmp_path / "keys", "--name", "lab"), "will not replace")
    os.chmod(private, 0o640)
    _one_line_error(run_cli("moma-export", hc, "--sign", private), "mode 0640")
    _one_line_error(run_cli("moma-export", hc, "--sign", tmp_path / "nope.key"), "does not exist")


def test_a_keystore_from_a_bundle_and_a_hosts_share(tmp_path):
    made = run_cli("moma-keys", "keystore", REPO / "bundles" / "Hopper-3x1", "--out", tmp_path / "ks")
    assert made.returncode == 0, made.stderr
    assert sorted(auth.Keystore.load(tmp_path / "ks").keys) == sorted(auth.keystore_nodes(3))
    share = run_cli("moma-keys", "share", tmp_path / "ks", "--nodes", "agent_2_policy", "--out", tmp_path / "host")
    assert share.returncode == 0, share.stderr
    assert sorted(auth.Keystore.load(tmp_path / "host").keys) == ["agent_2_policy", "moma_cli_publisher", "sim",
                                                                   "trainer"]
    extra = run_cli("moma-keys", "keystore", "--out", tmp_path / "ks2", "--nodes", "sim,robot_arm")
    assert extra.returncode == 0 and sorted(auth.Keystore.load(tmp_path / "ks2").keys) == ["robot_arm", "sim"]
    _one_line_error(run_cli("moma-keys", "keystore", "--out", tmp_path / "ks3"), "name the nodes")
    _one_line_error(run_cli("moma-keys", "keystore", "--out", tmp_path / "ks3", "--nodes", "a-b"), "node names")
    _one_line_error(run_cli("moma-keys", "keystore", "--out", tmp_path / "ks", "--nodes", "sim"), "will not replace")


def test_onnx_files_added_to_a_signed_bundle_are_signed_with_it(tmp_path):
    """`moma-export BUNDLE --onnx --sign KEY` signs after writing the ONNX files, so their sha256 is covered; --onnx
    alone on a signed bundle says the signature no longer verifies (and it does not)."""
    private, public = signing.write_key_pair(tmp_path / "keys", "lab")
    lab = signing.load_trusted_keys(public)
    hc = shutil.copytree(REPO / "bundles" / "HalfCheetah-2x3", tmp_path / "hc")
    both = run_cli("moma-export", hc, "--onnx", "--sign", private)
    assert both.returncode == 0, both.stderr
    m = bundle.read_manifest(hc, trusted_keys=lab)
    assert all("onnx" in a for a in m["agents"])
    assert bundle.onnx_file(hc, m, 1) == (hc / "agent_1.onnx").resolve()
    m["agents"][1]["onnx"]["sha256"] = "0" * 64
    (hc / "manifest.json").write_text(json.dumps(m))
    with pytest.raises(signing.SignatureError, match="bad signature"):
        bundle.read_manifest(hc, trusted_keys=lab)
    shipped = shutil.copytree(REPO / "bundles" / "HalfCheetah-2x3", tmp_path / "shipped")
    onnx_only = run_cli("moma-export", shipped, "--onnx")
    assert onnx_only.returncode == 0 and "no longer verifies" in onnx_only.stdout, onnx_only.stdout + onnx_only.stderr
