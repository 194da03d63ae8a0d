"""Bundle reads are bounded and confined (issue 37 item 3): a file behind a symlink out of the bundle, a file over
the cap (a 1 GiB sparse file), a FIFO, a manifest name that leaves the directory: each refused with one BundleError
before a byte of it is read (the cap is checked on the open file's size)."""
import json
import os
import shutil

import pytest

from conftest import REPO
from moma_ac.deploy import bundle
from moma_ac.deploy.bundle import BundleError

GiB = 1 << 30


@pytest.fixture
def hc(tmp_path):
    return shutil.copytree(REPO / "bundles" / "HalfCheetah-2x3", tmp_path / "hc")


def _sparse(path, size=GiB):
    with open(path, "wb") as f:
        f.truncate(size)  # no data blocks: reading it would cost the reader 1 GiB of memory
    return path


def test_a_symlink_out_of_the_bundle_is_refused(hc, tmp_path):
    os.remove(hc / "agent_0.safetensors")
    os.symlink(_sparse(tmp_path / "huge"), hc / "agent_0.safetensors")
    with pytest.raises(BundleError, match="symbolic link out of the bundle directory"):
        bundle.load_agent(hc, 0)
    with pytest.raises(BundleError, match="symbolic link out of the bundle directory"):
        bundle.load_team(hc)
    with pytest.raises(BundleError, match="symbolic link out of the bundle directory"):
        bundle.weights_files(hc)
    outside = tmp_path / "outside"
    outside.mkdir()
    shutil.move(hc / "manifest.json", outside / "manifest.json")
    os.symlink(outside / "manifest.json", hc / "manifest.json")
    with pytest.raises(BundleError, match="symbolic link out of the bundle directory"):
        bundle.read_manifest(hc)
    assert not bundle.is_bundle(hc)


def test_a_file_over_the_cap_is_refused_before_it_is_read(hc):
    """A 1 GiB sparse file as an agent's weights, directly and behind a symlink inside the bundle."""
    os.remove(hc / "agent_0.safetensors")
    _sparse(hc / "agent_0.safetensors")
    with pytest.raises(BundleError, match=f"{GiB} bytes, more than the cap of {bundle.MAX_FILE_BYTES}"):
        bundle.load_agent(hc, 0)
    os.rename(hc / "agent_0.safetensors", hc / "blob")
    os.symlink("blob", hc / "agent_0.safetensors")
    with pytest.raises(BundleError, match="more than the cap"):
        bundle.load_agent(hc, 0)
    with pytest.raises(BundleError, match="more than the cap"):
        bundle.load_agent(hc, 1, max_file_bytes=1000)  # the cap is a parameter


def test_a_symlink_inside_the_bundle_is_followed(hc):
    os.rename(hc / "agent_1.safetensors", hc / "agent_1.data")
    os.symlink("agent_1.data", hc / "agent_1.safetensors")
    assert bundle.load_agent(hc, 1).index == 1


def test_a_large_manifest_or_a_fifo_is_refused(hc):
    m = json.loads((hc / "manifest.json").read_text())
    m["training"]["padding"] = "x" * bundle.MAX_MANIFEST_BYTES
    (hc / "manifest.json").write_text(json.dumps(m))
    with pytest.raises(BundleError, match="more than the cap"):
        bundle.read_manifest(hc)
    m["training"].pop("padding")
    (hc / "manifest.json").write_text(json.dumps(m))
    os.remove(hc / "agent_1.safetensors")
    os.mkfifo(hc / "agent_1.safetensors")  # reading it would wait for a writer
    with pytest.raises(BundleError, match="not a regular file"):
        bundle.load_agent(hc, 1)


@pytest.mark.parametrize("name", ["../outside/agent_0.onnx", "/etc/passwd", "sub/agent_0.onnx", ".."])
def test_manifest_names_must_be_plain_names_in_the_bundle(hc, name):
    m = bundle.read_manifest(hc)
    m["agents"][0]["onnx"] = {"file": name, "sha256": "0" * 64}
    with pytest.raises(BundleError, match="not a plain file name inside the bundle directory"):
        bundle.onnx_file(hc, m, 0)
    m["agents"][0]["weights"] = name
    (hc / "manifest.json").write_text(json.dumps(m))
    with pytest.raises(BundleError, match="weights must be a file name in the bundle"):
        bundle.load_agent(hc, 0)


def test_an_onnx_file_out_of_the_bundle_or_over_the_cap_is_refused(hc, tmp_path):
    m = bundle.read_manifest(hc)
    m["agents"][0]["onnx"] = {"file": "agent_0.onnx", "sha256": "0" * 64}
    os.symlink(_sparse(tmp_path / "huge"), hc / "agent_0.onnx")
    with pytest.raises(BundleError, match="symbolic link out of the bundle directory"):
        bundle.onnx_file(hc, m, 0)
    os.remove(hc / "agent_0.onnx")
    _sparse(hc / "agent_0.onnx")
    with pytest.raises(BundleError, match="more than the cap"):
        bundle.onnx_file(hc, m, 0)
    os.truncate(hc / "agent_0.onnx", 10)
    assert bundle.onnx_file(hc, m, 0) == (hc / "agent_0.onnx").resolve()
    m["agents"][1].pop("onnx", None)
    with pytest.raises(BundleError, match="has no ONNX file for agent 1"):
        bundle.onnx_file(hc, m, 1)


def test_shipped_bundles_are_well_under_the_caps():
    """The caps' margin (bundle.py says why these values): the shipped files are ~100x under them."""
    for b in sorted((REPO / "bundles").glob("*/manifest.json")):
        assert b.stat().st_size * 100 < bundle.MAX_MANIFEST_BYTES
        for f in b.parent.glob("agent_*.safetensors"):
            assert f.stat().st_size * 100 < bundle.MAX_FILE_BYTES
