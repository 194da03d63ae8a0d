"""moma-dashboard over a running graph, seen in a real headless Chromium (Debian's, driven by Playwright):
the page loads and draws the bundle's front, moving the omega slider (or clicking the simplex picker) changes
the omega the agents act with, read back from their own actions; bad input and foreign origins are refused."""
import json
import subprocess
import sys
import shutil
import time
import urllib.error
import urllib.request

import numpy as np
import pytest
import torch
from playwright.sync_api import sync_playwright

from conftest import BIN, REPO
from ros_graph import policy_cmd, sim_cmd

CHROMIUM = shutil.which("chromium") or "/usr/bin/chromium"
# headless as root on a closed network: no sandbox, no GPU, no background connections (see the env notes)
CHROMIUM_ARGS = ["--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run", "--disable-background-networking",
                 "--disable-component-update", "--disable-sync"]
SHIPPED = REPO / "bundles" / "HalfCheetah-2x3"


def start_dashboard(procs, bundle) -> str:
    procs.start("dashboard", [str(BIN / "moma-dashboard"), str(bundle), "--port", "0"])
    deadline = time.monotonic() + 60
    while time.monotonic() < deadline:  # its first line names the URL (port 0: any free port)
        for line in procs.log("dashboard").splitlines():
            if line.startswith("moma-dashboard: http://"):
                return line.split()[1]
        assert procs.procs["dashboard"].poll() is None, procs.log("dashboard")
        time.sleep(0.1)
    raise AssertionError("the dashboard printed no URL: " + procs.log("dashboard"))


def get_state(url: str) -> dict:
    with urllib.request.urlopen(url + "state", timeout=10) as r:
        return json.loads(r.read())


def post(url: str, body, headers=None) -> tuple[int, dict]:
    req = urllib.request.Request(url + "preference", data=json.dumps(body).encode(), method="POST",
                                 headers={"Content-Type": "application/json", **(headers or {})})
    try:
        with urllib.request.urlopen(req, timeout=10) as r:
            return r.status, json.loads(r.read())
    except urllib.error.HTTPError as e:
        return e.code, json.loads(e.read())


def wait(predicate, timeout: float, what: str):
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if predicate():
            return
        time.sleep(0.1)
    raise AssertionError(f"timed out after {timeout}s waiting for {what}")


def acting_with(lis, n_agents: int, omega) -> bool:
    """Every agent's latest action carries omega (float32, as the agents publish it)."""
    want = np.float32(omega)
    return all(lis.actions[i] and np.allclose(lis.actions[i][-1][1], want, atol=1e-6) for i in range(n_agents))


def browser_page(p):
    browser = p.chromium.launch(executable_path=CHROMIUM, args=CHROMIUM_ARGS)
    return browser, browser.new_page(viewport={"width": 1280, "height": 860})


def test_dashboard_page_shows_the_front_and_its_slider_moves_the_agents(ros, tmp_path):
    procs, lis = ros
    procs.start("sim", sim_cmd(episodes=0, max_episode_steps=200, preference=[0.5, 0.5]))
    for i in range(2):
        procs.start(f"agent_{i}", policy_cmd(SHIPPED, i))
    url = start_dashboard(procs, SHIPPED)
    wait(lambda: len(get_state(url)["episodes"]) >= 1 and all(a["omega"] for a in get_state(url)["agents"]), 90,
         "an episode and both agents' omega on the dashboard")
    front = json.loads((SHIPPED / "manifest.json").read_text())["front"]
    with sync_playwright() as p:
        browser, page = browser_page(p)
        try:
            page.goto(url)
            page.wait_for_function("document.getElementById('front').data && "
                                   "document.getElementById('front').data.length === 5", timeout=30_000)
            assert page.evaluate("document.getElementById('front').data[1].x.length") == len(front)
            assert page.locator("#title").inner_text() == "MOMA dashboard: HalfCheetah-2x3 (/moma)"
            # the slider is omega_0: each end labelled by its omega (the left end is (0, 1), not "forward_velocity")
            assert page.locator("#slider-left").inner_text() == "(0, 1): only control_cost"
            assert page.locator("#slider-right").inner_text() == "(1, 0): only forward_velocity"
            page.locator("#omega-slider").fill("0.8")  # a user dragging the slider to 0.8 and letting go
            lis.wait_for(lambda: acting_with(lis, 2, [0.8, 0.2]), 30, "both agents acting with omega [0.8, 0.2]")
            page.wait_for_function("document.querySelector('#agent-1 .omega').textContent === '[0.800, 0.200]'",
                                   timeout=10_000)
            assert page.locator("#active").inner_text() == "[0.800, 0.200]"
            # the newest episode row is one the agents ran with the slider's omega (the screenshot shows it)
            page.wait_for_function("document.querySelector('#episodes tbody tr td:nth-child(2)').textContent"
                                   " === '[0.80, 0.20]'", timeout=60_000)
            # the episode the slider moved in is shown as switched (both omegas, the step), not by its last omega
            switched = page.locator("#episodes td.switched").first.inner_text()
            assert switched.startswith("[0.50, 0.50] -> [0.80, 0.20] at step ") and switched.endswith("(switched)")
            step = int(switched.split("at step ")[1].split()[0])
            assert 0 < step < 200
            shot = tmp_path / "dashboard.png"
            page.screenshot(path=str(shot), full_page=True)
        finally:
            browser.close()
    assert shot.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and shot.stat().st_size > 30_000


def test_dashboard_refuses_bad_omegas_and_foreign_origins(ros, actor_and_bundle):
    procs, lis = ros
    _, path = actor_and_bundle
    procs.start("sim", sim_cmd(episodes=0, max_episode_steps=100000, preference=[0.3, 0.7]))
    for i in range(2):
        procs.start(f"agent_{i}", policy_cmd(path, i))
    url = start_dashboard(procs, path)
    lis.wait_for(lambda: acting_with(lis, 2, [0.3, 0.7]), 60, "the agents on the start-up omega")
    wait(lambda: get_state(url)["preference_subscribers"] >= 1, 30, "the dashboard matched with the sim")
    assert post(url, {"omega": "0.5"})[0] == 400 and post(url, {"omega": [0.5]})[0] == 400
    assert post(url, {"omega": [0.5, float("nan")]})[0] == 400 and post(url, {"omega": [0.5, None]})[0] == 400
    # a cross-site page's script, and a page reaching us by a rebound DNS name: refused before anything is published
    assert post(url, {"omega": [0.9, 0.1]}, {"Origin": "http://evil.example"})[0] == 403
    port = url.rsplit(":", 1)[1].strip("/")
    assert post(url, {"omega": [0.9, 0.1]}, {"Host": f"evil.example:{port}"})[0] == 403
    # well-formed but outside the simplex: sent to the sim (its owner), refused there as from any publisher, and the
    # answer is the sim's verdict with its reason (422), not "published"
    code, body = post(url, {"omega": [-1.0, 2.0]})
    assert code == 422 and body["error"] == "the sim refused it: preference [-1.0, 2.0] has negative values", body
    assert body["active"] == pytest.approx([0.3, 0.7]) and body["verdict"]["accepted"] is False
    code, body = post(url, {"omega": [0.8, 0.8]})  # refused, not normalised
    assert code == 422 and "preference [0.8, 0.8] sums to 1.6, not 1" in body["error"], body
    lis.wait_for(lambda: lis.diag.get("sim", {}).get("rejected_preferences") == "2", 20, "the sim's refusals")
    assert acting_with(lis, 2, [0.3, 0.7]) and get_state(url)["active_preference"] == pytest.approx([0.3, 0.7])
    assert get_state(url)["last_verdict"]["reason"].startswith("preference [0.8, 0.8]")
    code, body = post(url, {"omega": [0.6, 0.4]})
    assert code == 200 and body["accepted"] is True and body["active"] == pytest.approx([0.6, 0.4]), body
    lis.wait_for(lambda: acting_with(lis, 2, [0.6, 0.4]), 30, "the agents on the dashboard's omega")


def test_dashboard_simplex_picker_for_three_objectives(ros3, tmp_path):
    from moma_ac.deploy import bundle
    from moma_ac.core import testbed
    from moma_ac.core.networks import MultiHeadActor
    procs, lis = ros3
    spec = testbed.task_spec("Hopper-3x1-3obj")
    torch.manual_seed(0)
    path = bundle.export(MultiHeadActor(spec.obs_dim, spec.act_dims, 3, (32,)), spec, tmp_path / "bundle3",
                         algorithm="moma-td3", steps=0, seed=0)
    procs.start("sim", sim_cmd(task="Hopper-3x1-3obj", episodes=0, max_episode_steps=100000))
    for i in range(3):
        procs.start(f"agent_{i}", policy_cmd(path, i, task="Hopper-3x1-3obj"))
    url = start_dashboard(procs, path)
    third = [1 / 3] * 3
    lis.wait_for(lambda: acting_with(lis, 3, third), 60, "the agents on the default omega")
    with sync_playwright() as p:
        browser, page = browser_page(p)
        try:
            page.goto(url)
            page.wait_for_function("document.getElementById('front').data !== undefined", timeout=30_000)
            assert page.locator("#omega-slider").is_hidden() and page.locator("#simplex").is_visible()
            box = page.locator("#simplex").bounding_box()
            # the bottom-left corner of the triangle (viewBox 260x230: vertex (10, 218)) is the second objective
            page.mouse.click(box["x"] + 14 * box["width"] / 260, box["y"] + 216 * box["height"] / 230)
            lis.wait_for(lambda: all(lis.actions[i] and lis.actions[i][-1][1][1] > 0.95 for i in range(3)), 30,
                         "the agents on an omega near the second objective's vertex")
        finally:
            browser.close()


def lan_address() -> str:
    """This machine's first non-loopback IPv4 address (a request from it is not a loopback request)."""
    import subprocess
    addresses = [a for a in subprocess.run(["hostname", "-I"], capture_output=True, text=True).stdout.split()
                 if "." in a and not a.startswith("127.")]
    assert addresses, "this test needs a non-loopback IPv4 address on the machine (hostname -I)"
    return addresses[0]


def request(url: str, path: str = "state", headers=None, data: bytes | None = None, method: str = "GET"):
    """(status, headers, body) of one request; redirects not followed."""
    class NoRedirect(urllib.request.HTTPRedirectHandler):
        def redirect_request(self, *a, **k):
            return None
    opener = urllib.request.build_opener(NoRedirect)
    req = urllib.request.Request(url + path, data=data, method=method, headers=headers or {})
    try:
        with opener.open(req, timeout=10) as r:
            return r.status, dict(r.headers), r.read()
    except urllib.error.HTTPError as e:
        return e.code, dict(e.headers), e.read()


def test_dashboard_beyond_loopback_needs_a_token_and_checks_host_against_the_address_it_arrived_on(ros, tmp_path):
    """Issue 37 item 6: --bind 0.0.0.0 is refused without a token; with one, every request carries it (bearer or the
    cookie the page sets from ?token=), a request from the LAN naming 127.0.0.1 in its Host is refused (it was
    accepted and published omega), and a body over MAX_BODY is 413 before it is read (300 MB were read whole)."""
    from moma_bringup import dashboard

    procs, _ = ros
    refused = subprocess.run([str(BIN / "moma-dashboard"), str(SHIPPED), "--bind", "0.0.0.0", "--port", "0"],
                             env=procs.env, capture_output=True, text=True, timeout=60)
    assert refused.returncode == 2 and "give --token-file FILE" in refused.stderr, refused.stderr
    assert len(refused.stderr.strip().splitlines()) == 1
    token = "t0ken-" + "a" * 20
    (tmp_path / "token").write_text(token + "\n")
    procs.start("dashboard", [str(BIN / "moma-dashboard"), str(SHIPPED), "--bind", "0.0.0.0", "--port", "0",
                              "--token-file", str(tmp_path / "token")])
    deadline = time.monotonic() + 60
    while not (urls := [l.split()[1] for l in procs.log("dashboard").splitlines() if l.startswith("moma-dashboard: http")]):
        assert time.monotonic() < deadline and procs.procs["dashboard"].poll() is None, procs.log("dashboard")
        time.sleep(0.1)
    port = urls[0].rsplit(":", 1)[1].strip("/")
    lan = f"http://{lan_address()}:{port}/"
    loop = f"http://127.0.0.1:{port}/"
    bearer = {"Authorization": f"Bearer {token}"}
    assert request(loop)[0] == 401 and request(lan)[0] == 401  # no token
    assert request(lan, headers={"Authorization": "Bearer " + "b" * 26})[0] == 401  # another token
    assert request(loop, headers=bearer)[0] == 200 and request(lan, headers=bearer)[0] == 200
    # from the LAN, a Host naming the loopback address (a rebinding page, or a spoofed header): refused
    assert request(lan, headers={**bearer, "Host": f"127.0.0.1:{port}"})[0] == 403
    assert request(lan, headers={**bearer, "Host": f"localhost:{port}"})[0] == 403
    # the page opened once with ?token=: a cookie (HttpOnly, SameSite=Strict) and a redirect to the clean URL
    status, headers, _ = request(lan, path=f"?token={token}")
    assert status == 302 and headers["Location"] == "/"
    cookie = headers["Set-Cookie"]
    assert cookie.startswith(f"{dashboard.TOKEN_COOKIE}={token}") and "HttpOnly" in cookie and "SameSite=Strict" in cookie
    assert request(lan, headers={"Cookie": cookie.split(";")[0]})[0] == 200
    # a body over the limit: 413, before anything is parsed or published
    big = json.dumps({"omega": [0.5] * 2000}).encode()
    assert len(big) > dashboard.MAX_BODY
    assert request(lan, "preference", {**bearer, "Content-Type": "application/json"}, big, "POST")[0] == 413


@pytest.mark.parametrize("local, host, origin, presented, expect", [
    ("127.0.0.1", "127.0.0.1:80", None, [], None),
    ("127.0.0.1", "localhost:80", "http://localhost:80", [], None),
    ("192.0.2.2", "127.0.0.1:80", None, [], 403),  # a LAN request naming loopback
    ("192.0.2.2", "192.0.2.2:80", "http://192.0.2.2:80", [], None),
    ("192.0.2.2", "192.0.2.2:80", "http://evil.example", [], 403),
    ("127.0.0.1", "evil.example:80", None, [], 403),  # DNS rebinding
])
def test_dashboard_refusal_rule(local, host, origin, presented, expect):
    from moma_bringup.dashboard import host_names, refusal
    got = refusal(host, origin, host_names(local, 80, set()), set(), None, presented)
    assert (got and got[0]) == expect or (got is None and expect is None), got
    with_token = refusal(host, origin, host_names(local, 80, set()), set(), "x" * 20, ["y" * 20])
    assert with_token is not None  # a wrong token is never enough


BAD_MESSAGES = """
import sys, time, rclpy
from std_msgs.msg import String
from moma_interfaces.msg import ObjectiveVector
rclpy.init()
node = rclpy.create_node("stranger")
from moma_common import graph
episodes = node.create_publisher(String, "/moma/episode", graph.EPISODES)
rewards = node.create_publisher(ObjectiveVector, "/moma/reward", 10)
deadline = time.monotonic() + 30
while (episodes.get_subscription_count() < 1 or rewards.get_subscription_count() < 1) and time.monotonic() < deadline:
    rclpy.spin_once(node, timeout_sec=0.1)
for text in ("not json", "[1, 2]", '{"return": [1]}'):
    episodes.publish(String(data=text))
for values in ([], [float("nan"), 1.0], [1.0, 2.0, 3.0]):
    rewards.publish(ObjectiveVector(values=values))
for _ in range(20):
    rclpy.spin_once(node, timeout_sec=0.05)
print("sent", flush=True)
"""


def test_dashboard_refuses_unreadable_messages_and_keeps_serving(ros):
    """Issue 37 item 2: an empty ObjectiveVector on reward or a non-JSON episode ended the dashboard; now each is
    refused, counted per topic, and the page keeps answering."""
    procs, _ = ros
    url = start_dashboard(procs, SHIPPED)
    r = subprocess.run([sys.executable, "-c", BAD_MESSAGES], env=procs.env, capture_output=True, text=True, timeout=90)
    assert r.returncode == 0 and "sent" in r.stdout, r.stderr
    wait(lambda: get_state(url)["rejected_messages"] == {"/moma/episode": 3, "/moma/reward": 3}, 30, "six refusals counted")
    assert procs.procs["dashboard"].poll() is None and get_state(url)["episodes"] == []
