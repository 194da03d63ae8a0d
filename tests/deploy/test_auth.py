"""Authenticated messages (issue 37 item 1): HMAC-SHA256 tags over (topic, stamp, sender, payload) from per-node
keys (a Keystore directory, mode 0600 checked) or moma-stack's per-run key; a flipped byte, another node's key, a
sender that does not own the topic, a replay and an out-of-window stamp are each refused with one AuthError."""
import os

import numpy as np
import pytest

from moma_ac.deploy import auth
from moma_ac.deploy.auth import AuthError

TOPIC = "/moma/agent_0/action"


class Clock:
    """A settable wall clock in ns (the tests move time instead of sleeping)."""
    def __init__(self, t=1_700_000_000 * 10**9):
        self.t = t

    def __call__(self):
        return self.t


@pytest.fixture
def keystore(tmp_path):
    auth.write_keystore(tmp_path / "ks", auth.keystore_nodes(2))
    return auth.Keystore.load(tmp_path / "ks")


def _action(**change):
    fields = dict(control=[0.1, -0.5, 1.0], name=["bthigh", "bshin", "bfoot"], preference=[0.8, 0.2],
                  stamp_ns=12_000_000, sim_run="run-1")
    return auth.action_payload(**{**fields, **change})


PAYLOADS = [auth.action_payload([0.1, -0.5], ["a", "b"], [0.8, 0.2], 5, "r"), auth.preference_payload([0.8, 0.2], "id-1"),
            auth.bundle_announcement_payload("/opt/moma/hc23"), auth.weights_payload('{"format": 1}', b"\x01" * 100, 1)]


@pytest.mark.parametrize("payload", PAYLOADS, ids=["action", "preference", "policy_bundle", "policy_weights"])
def test_tag_and_verify_round_trip(keystore, payload):
    clock = Clock()
    token = auth.Tagger(keystore.key("agent_0_policy"), "agent_0_policy", clock).token(TOPIC, payload)
    verifier = auth.Verifier(keystore.keys.get, clock=clock)
    assert verifier.verify(TOPIC, payload, token, owners=["agent_0_policy"]) == "agent_0_policy"


def test_a_flipped_byte_is_refused(keystore):
    clock = Clock()
    tagger, verifier = auth.Tagger(keystore.key("sim"), "sim", clock), auth.Verifier(keystore.keys.get, clock=clock)
    payload = _action()
    token = tagger.token(TOPIC, payload)
    for i in (0, len(payload) // 2, len(payload) - 1):
        flipped = bytearray(payload)
        flipped[i] ^= 0x01
        with pytest.raises(AuthError, match="does not match"):
            verifier.verify(TOPIC, bytes(flipped), token)
    with pytest.raises(AuthError, match="does not match"):  # the same message on another topic
        verifier.verify("/moma/agent_1/action", payload, token)
    bad_tag = token[:-2] + ("A" if token[-2] != "A" else "B") + token[-1]
    with pytest.raises(AuthError, match="does not match"):
        verifier.verify(TOPIC, payload, bad_tag)
    assert verifier.verify(TOPIC, payload, token) == "sim"  # the forged ones changed no state


def test_each_field_of_a_message_kind_is_covered():
    base = _action()
    for change in (dict(control=[0.1, -0.5, 0.9]), dict(name=["bthigh", "bshin", "ffoot"]), dict(preference=[0.7, 0.3]),
                   dict(stamp_ns=12_000_001), dict(sim_run="run-2")):
        assert _action(**change) != base, change
    assert auth.preference_payload([0.8, 0.2], "a") != auth.preference_payload([0.8, 0.2], "b")
    assert auth.weights_payload("{}", b"x", 0) != auth.weights_payload("{}", b"x", 1)
    assert auth.weights_payload("{}", b"x", 0) != auth.weights_payload("{}", b"y", 0)
    # float32[] fields are encoded as the message carries them: the receiver's float32 values give the same bytes
    assert auth.preference_payload([0.8, 0.2]) == auth.preference_payload(np.array([0.8, 0.2], dtype=np.float32))


def test_another_nodes_key_or_a_sender_that_does_not_own_the_topic_is_refused(keystore):
    clock = Clock()
    verifier = auth.Verifier(keystore.keys.get, clock=clock)
    payload = _action()
    impostor = auth.Tagger(keystore.key("agent_1_policy"), "agent_0_policy", clock)  # agent 1's key, agent 0's name
    with pytest.raises(AuthError, match="does not match"):
        verifier.verify(TOPIC, payload, impostor.token(TOPIC, payload))
    honest_1 = auth.Tagger(keystore.key("agent_1_policy"), "agent_1_policy", clock)
    with pytest.raises(AuthError, match="does not own it"):
        verifier.verify(TOPIC, payload, honest_1.token(TOPIC, payload), owners=["agent_0_policy"])
    stranger = auth.Tagger(os.urandom(32), "intruder", clock)
    with pytest.raises(AuthError, match="has no key here"):
        verifier.verify(TOPIC, payload, stranger.token(TOPIC, payload))
    for junk in ("", "v1:sim:12", "v0:sim:1:AAAA", "v1:sim:x:AAAA", "v1:sim:1:AAAA"):
        with pytest.raises(AuthError, match="token"):
            verifier.verify(TOPIC, payload, junk)


def test_a_replayed_or_older_message_is_refused(keystore):
    clock = Clock()
    tagger = auth.Tagger(keystore.key("agent_0_policy"), "agent_0_policy", clock)
    verifier = auth.Verifier(keystore.keys.get, clock=clock)
    first, second = tagger.token(TOPIC, _action()), tagger.token(TOPIC, _action())  # same ns: stamps still differ
    clock.t += 10**6
    verifier.verify(TOPIC, _action(), second)
    with pytest.raises(AuthError, match="replay"):
        verifier.verify(TOPIC, _action(), second)
    with pytest.raises(AuthError, match="replay"):
        verifier.verify(TOPIC, _action(), first)  # older than the last accepted
    other_topic = "/moma/preference"  # the window is per (sender, topic)
    verifier.verify(other_topic, b"p", tagger.token(other_topic, b"p"))


def test_an_out_of_window_stamp_is_refused(keystore):
    clock = Clock()
    tagger = auth.Tagger(keystore.key("sim"), "sim", clock)
    verifier = auth.Verifier(keystore.keys.get, window_s=10.0, clock=Clock(clock.t + 11 * 10**9))
    with pytest.raises(AuthError, match="outside the 10 s window"):
        verifier.verify(TOPIC, b"x", tagger.token(TOPIC, b"x"))
    verifier.clock = Clock(clock.t - 11 * 10**9)  # a stamp from the future (a clock 11 s ahead)
    with pytest.raises(AuthError, match="outside the 10 s window"):
        verifier.verify(TOPIC, b"x", tagger.token(TOPIC, b"x"))


def test_keystore_files_and_a_group_readable_key_is_refused(tmp_path, keystore):
    d = tmp_path / "ks"
    assert os.stat(d).st_mode & 0o777 == 0o700
    assert sorted(p.stem for p in d.glob("*.key")) == sorted(auth.keystore_nodes(2))
    assert all(os.stat(p).st_mode & 0o777 == 0o600 for p in d.glob("*.key"))
    assert len(set(keystore.keys.values())) == len(keystore.keys)  # one key per node
    assert keystore.key("sim").hex() not in repr(keystore)  # secrets stay out of logs and tracebacks
    with pytest.raises(AuthError, match="will not replace existing keys"):
        auth.write_keystore(d, ["sim"])
    os.chmod(d / "sim.key", 0o644)
    with pytest.raises(AuthError, match="mode 0644"):
        auth.Keystore.load(d)
    os.chmod(d / "sim.key", 0o600)
    (d / "sim.key").write_text("not hex\n")
    with pytest.raises(AuthError, match="not a key"):
        auth.Keystore.load(d)


def test_a_hosts_share_holds_what_its_nodes_tag_and_check(tmp_path, keystore):
    agent_host = auth.write_share(tmp_path / "ks", ["agent_1_policy"], tmp_path / "host2")
    assert sorted(p.stem for p in agent_host) == ["agent_1_policy", "moma_cli_publisher", "sim", "trainer"]
    share = auth.Keystore.load(tmp_path / "host2")
    assert share.key("agent_1_policy") == keystore.key("agent_1_policy") and "agent_0_policy" not in share.keys
    sim_host = auth.write_share(tmp_path / "ks", ["sim"], tmp_path / "host1")
    assert sorted(p.stem for p in sim_host) == sorted(keystore.keys)
    tool_host = auth.write_share(tmp_path / "ks", ["moma_pref"], tmp_path / "host3")
    assert [p.stem for p in tool_host] == ["moma_pref"]
    with pytest.raises(AuthError, match="no key for"):
        auth.write_share(tmp_path / "ks", ["agent_7_policy"], tmp_path / "host4")


def test_the_run_key_comes_from_the_environment_only():
    key = auth.new_run_key()
    env = {auth.RUN_KEY_ENV: key}
    tagger, verifier = auth.node_auth("agent_0_policy", environ=env)
    sim_tagger, _ = auth.node_auth("sim", environ=env)
    assert verifier.verify(TOPIC, b"a", tagger.token(TOPIC, b"a")) == "agent_0_policy"
    assert verifier.verify("/moma/active_preference", b"w", sim_tagger.token("/moma/active_preference", b"w")) == "sim"
    other = auth.Tagger(bytes.fromhex(auth.new_run_key()), "agent_0_policy")  # another run's key
    with pytest.raises(AuthError, match="does not match"):
        verifier.verify(TOPIC, b"b", other.token(TOPIC, b"b"))
    assert auth.node_auth("sim", environ={}) is None
    with pytest.raises(AuthError, match="not a key"):
        auth.node_auth("sim", environ={auth.RUN_KEY_ENV: "abc"})
    assert auth.new_run_key() != key
