"""moma-dashboard: a local web page over a running stack.

    moma-dashboard BUNDLE [--namespace /moma] [--port 8080] [--bind 127.0.0.1] [--allow-origin URL ...]
    moma-dashboard BUNDLE --bind 0.0.0.0 --token-file FILE     # reachable from the LAN: a bearer token required

The page shows the bundle's offline front (every evaluated omega's return, the front highlighted) with the
live episode's running return and the last episodes' returns on it, the omega each agent acts with (read
from its actions), the sim's and every agent's diagnostics (misses, rejected messages, round-trip p50/p99),
and an omega slider (2 objectives; a simplex picker for 3) that asks the sim for that omega on the stack's
`preference` topic; the sim checks it as it checks any publisher's (moma_ac.deploy.omega's rule: a point of the
simplex, never normalised), and POST /preference answers with the sim's verdict from preference_verdict: 200 and
the active omega when it accepted, 422 and its reason when it refused, 504 when no verdict came.

Served from the installed packages (Flask, plotly.js from the plotly package): nothing needs the internet.
Binds 127.0.0.1; requests whose Host or Origin is not the address they arrived on are refused (403) unless
--allow-origin names them (DNS rebinding and cross-site posts from other pages the browser has open): a request
from the LAN naming 127.0.0.1 in its Host is refused. Another --bind than a loopback address needs a token
(--token-file, or --token): every request then carries it (`Authorization: Bearer TOKEN`, or the cookie the page
sets when opened once as http://HOST:PORT/?token=TOKEN), else 401. Request bodies over MAX_BODY bytes: 413.
"""
from __future__ import annotations

import argparse
import hmac
import ipaddress
import json
import math
import sys
import threading
import time
import uuid
from collections import deque
from pathlib import Path
from urllib.parse import urlsplit

import numpy as np
import rclpy
from diagnostic_msgs.msg import DiagnosticArray
from rclpy.executors import ExternalShutdownException
from rclpy.node import Node
from rclpy.qos import QoSProfile, ReliabilityPolicy, HistoryPolicy
from std_msgs.msg import Float32MultiArray, String

from moma_ac.deploy import bundle as bundles
from moma_ac.util.cli_args import add_bundle, bundle_of
from moma_ac.util.errors import MomaError
from moma_common import graph
from moma_interfaces.msg import AgentAction, ObjectiveVector

PAGE = Path(__file__).with_name("dashboard_page")
LAST_EPISODES = 20
VERDICT_WAIT_S = 5.0  # POST /preference waits this long for the sim's verdict
RESEND_S = 0.5  # ... sending the request again (same id) this often until it comes
MAX_BODY = 4096  # bytes of a request body: {"omega": [...]} is tens; a 300 MB body was read whole before
TOKEN_COOKIE = "moma_dashboard_token"
OFFLINE_EPISODE_STEPS = 1000  # moma-eval's and training's evaluation episodes (the paper's 1000)
# the latest action is all the page needs: best effort, so a slow browser never holds back the stack
LATEST = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1, reliability=ReliabilityPolicy.BEST_EFFORT)
# every step's reward, for the running return (reliable, with room for a burst of lockstep steps)
EVERY_REWARD = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=200, reliability=ReliabilityPolicy.RELIABLE)


class DashboardNode(Node):
    """Keeps what the page shows, updated by the stack's topics; `snapshot()` is read by the HTTP threads."""

    def __init__(self, manifest: dict, offline: dict, namespace: str):
        super().__init__("dashboard", namespace=namespace)
        self.lock = threading.Lock()
        self.n_agents, self.objectives = len(manifest["agents"]), list(manifest["objectives"])
        self.static = {"task": manifest["task_id"], "objectives": self.objectives, "namespace": namespace, **offline}
        self.episodes = deque(maxlen=LAST_EPISODES)
        self.running, self.running_steps = np.zeros(len(self.objectives)), 0
        self.active = None  # the sim's active omega
        self.agent_omega = [None] * self.n_agents
        self.status = {}  # diagnostic status name (namespace stripped) -> {level, message, values}
        self.pref_pub = self.create_publisher(Float32MultiArray, graph.preference_topic(namespace), graph.LATCHED)
        self.verdicts, self.verdict_cond = {}, threading.Condition(self.lock)  # request id -> the sim's verdict
        self.last_verdict = None
        self.request_prefix = f"moma-dashboard/{uuid.uuid4().hex[:8]}/"  # this dashboard's requests' ids
        self.rejected = {}  # topic -> messages refused (unreadable), shown on the page
        sub = self.guarded_subscription
        sub(String, graph.preference_verdict_topic(namespace), self.on_verdict, graph.VERDICTS)
        sub(String, graph.topic(namespace, "episode"), self.on_episode, graph.EPISODES)
        sub(ObjectiveVector, graph.topic(namespace, "reward"), self.on_reward, EVERY_REWARD)
        sub(Float32MultiArray, graph.active_preference_topic(namespace), self.on_active, graph.LATCHED)
        for i in range(self.n_agents):
            sub(AgentAction, graph.action_topic(namespace, i), lambda m, i=i: self.on_action(i, m), LATEST)
        sub(DiagnosticArray, "/diagnostics", self.on_diagnostics, 10)
        self.prefix = namespace.rstrip("/") + "/"

    def guarded_subscription(self, kind, topic: str, callback, qos) -> None:
        """A subscription whose callback never ends the node: a message it cannot read (bad JSON, wrong lengths,
        NaN) is refused, counted per topic and logged at most once a second."""
        def guarded(msg):
            try:
                callback(msg)
            except Exception as e:  # noqa: BLE001 - anything a stranger's message raises: refused, not fatal
                with self.lock:
                    self.rejected[topic] = self.rejected.get(topic, 0) + 1
                self.get_logger().warn(f"{topic}: message refused ({type(e).__name__}: {e})", throttle_duration_sec=1.0)
        self.create_subscription(kind, topic, guarded, qos)

    # --- ROS callbacks: short, under the lock; any message they cannot read is refused and counted (`guarded`) ---
    def on_episode(self, msg: String) -> None:
        e = json.loads(msg.data)
        if not isinstance(e, dict) or len(e.get("return") or []) != len(self.objectives):
            raise ValueError("not an episode summary of this task")
        with self.lock:
            self.episodes.append({k: e.get(k) for k in ("episode", "return", "preference", "steps",
                                                        "preference_segments")})
            self.running, self.running_steps = np.zeros(len(self.objectives)), 0

    def on_reward(self, msg: ObjectiveVector) -> None:
        values = np.asarray(msg.values, dtype=np.float64)
        if values.shape != (len(self.objectives),) or not np.isfinite(values).all():
            raise ValueError(f"reward needs {len(self.objectives)} finite values, got {values.size}")
        with self.lock:
            self.running += values
            self.running_steps += 1

    def on_active(self, msg: Float32MultiArray) -> None:
        with self.lock:
            self.active = [round(float(x), 6) for x in msg.data]

    def on_verdict(self, msg: String) -> None:
        v = json.loads(msg.data)
        if not isinstance(v, dict) or not isinstance(v.get("id", ""), str):
            raise ValueError("not a verdict")
        with self.verdict_cond:
            self.last_verdict = v
            if v.get("id", "").startswith(self.request_prefix):
                self.verdicts[v["id"]] = v
                self.verdict_cond.notify_all()

    def on_action(self, i: int, msg: AgentAction) -> None:
        with self.lock:
            self.agent_omega[i] = [round(float(x), 6) for x in msg.preference]

    def on_diagnostics(self, msg: DiagnosticArray) -> None:
        with self.lock:
            for s in msg.status:
                if s.name.startswith(self.prefix):
                    level = int.from_bytes(s.level, "little") if isinstance(s.level, bytes) else int(s.level)
                    self.status[s.name[len(self.prefix):]] = {"level": level, "message": s.message,
                                                              "values": {kv.key: kv.value for kv in s.values}}

    # --- what the page reads and sends ---
    def snapshot(self) -> dict:
        with self.lock:
            agents = [{"agent": i, "omega": self.agent_omega[i], "sim": self.status.get(f"sim/agent_{i}"),
                       "policy": self.status.get(graph.policy_node_name(i))} for i in range(self.n_agents)]
            return {**self.static, "active_preference": self.active, "episodes": list(self.episodes),
                    "running": {"return": self.running.tolist(), "steps": self.running_steps},
                    "sim": self.status.get(graph.SIM_NODE), "agents": agents, "last_verdict": self.last_verdict,
                    "preference_subscribers": self.pref_pub.get_subscription_count(),
                    "rejected_messages": dict(self.rejected)}

    def request_preference(self, omega: list[float], wait: float = VERDICT_WAIT_S) -> dict | None:
        """Ask the sim for omega (a request id'd preference message) and wait (an HTTP thread; the ROS callbacks
        run in the main thread) for its verdict: the verdict (graph.verdict's fields), or None after `wait` s."""
        rid = f"{self.request_prefix}{uuid.uuid4().hex[:12]}"
        request = graph.preference_request(omega, rid)
        deadline = time.monotonic() + wait
        with self.verdict_cond:
            # the sim reads `preference` best effort (publishers of every QoS match): a sample can be lost, so the
            # request is sent again with its id until the verdict comes (the sim judges an id once), as moma-pref
            while rid not in self.verdicts and time.monotonic() < deadline:
                self.pref_pub.publish(request)
                self.verdict_cond.wait(min(RESEND_S, deadline - time.monotonic()))
            return self.verdicts.pop(rid, None)


def offline_front(path: str, manifest: dict) -> dict:
    """The bundle's own evaluation: every omega's mean return (metrics.json) and the front (manifest)."""
    front = manifest.get("front") or []
    returns = front
    metrics_file = Path(path) / "metrics.json"
    if metrics_file.is_file():
        returns = json.loads(metrics_file.read_text()).get("returns", front)
    # the offline returns are over 1000-step episodes (the paper's evaluation): the page scales live ones to it
    return {"front": front, "returns": returns, "offline_episode_steps": OFFLINE_EPISODE_STEPS}


def parse_omega(body, d: int) -> list[float]:
    """The page's omega: d finite numbers (the sim, omega's owner, decides whether it is a valid preference)."""
    omega = body.get("omega") if isinstance(body, dict) else None
    if not isinstance(omega, list) or len(omega) != d or \
            not all(isinstance(x, (int, float)) and not isinstance(x, bool) and math.isfinite(x) for x in omega):
        raise ValueError(f"send {{\"omega\": [{d} finite numbers]}}")
    return [float(x) for x in omega]


def is_loopback(address: str) -> bool:
    try:
        return ipaddress.ip_address(address.split("%")[0]).is_loopback
    except ValueError:
        return False


def host_names(local: str, port: int, allowed_hosts: set[str]) -> set[str]:
    """The Host values a request that arrived on local address `local` may carry: the loopback names for a
    loopback connection, else only that address itself; plus --allow-origin's hosts for either."""
    if is_loopback(local):
        return allowed_hosts | {f"{h}:{port}" for h in ("127.0.0.1", "localhost", "[::1]")}
    return allowed_hosts | {f"[{local}]:{port}" if ":" in local else f"{local}:{port}"}


def refusal(host: str, origin: str | None, allowed: set[str], origins: set[str], token: str | None,
            presented: list[str]) -> tuple[int, str] | None:
    """(status, reason) a request is refused with, or None: the Host the address it arrived on allows (a
    rebound DNS name, or a LAN request naming 127.0.0.1), an Origin of this server's (another page's script),
    and with a token one of `presented` equal to it (compared in constant time)."""
    if host not in allowed:
        return 403, f"host {host!r} is not allowed (see --allow-origin)"
    if origin is not None and origin not in origins | {f"http://{h}" for h in allowed}:  # this page's own, or given
        return 403, f"origin {origin!r} is not allowed (see --allow-origin)"
    if token is not None and not any(hmac.compare_digest(p.encode(), token.encode()) for p in presented if p):
        return 401, "a token is required (Authorization: Bearer TOKEN, or open the page once at /?token=TOKEN)"
    return None


def make_app(node: DashboardNode, allowed_hosts: set[str], allowed_origins: set[str], port: int = 0,
             token: str | None = None):
    import flask
    from plotly.offline import get_plotlyjs

    app = flask.Flask(__name__, static_folder=None)
    app.config["MAX_CONTENT_LENGTH"] = MAX_BODY  # werkzeug answers 413 before reading more
    plotly_js = get_plotlyjs()

    @app.before_request
    def local_only():
        req = flask.request
        sock = req.environ.get("werkzeug.socket")
        local = sock.getsockname()[0] if sock is not None else req.environ.get("SERVER_NAME", "")
        bearer = req.headers.get("Authorization", "")
        presented = [bearer[7:] if bearer.startswith("Bearer ") else "", req.cookies.get(TOKEN_COOKIE, ""),
                     req.args.get("token", "") if req.path == "/" and req.method == "GET" else ""]
        refused = refusal(req.headers.get("Host", ""), req.headers.get("Origin"),
                          host_names(local, port, allowed_hosts), allowed_origins, token, presented)
        if refused:
            return flask.jsonify(error=refused[1]), refused[0]
        if token is not None and req.args.get("token"):  # the page opened with ?token=: a cookie, then a clean URL
            response = flask.redirect("/")
            response.set_cookie(TOKEN_COOKIE, token, httponly=True, samesite="Strict")
            return response

    @app.get("/")
    def index():
        return flask.send_file(PAGE / "index.html")

    @app.get("/dashboard.js")
    def script():
        return flask.send_file(PAGE / "dashboard.js")

    @app.get("/plotly.min.js")
    def plotly():
        return flask.Response(plotly_js, mimetype="application/javascript")

    @app.get("/state")
    def state():
        return flask.jsonify(node.snapshot())

    @app.post("/preference")
    def preference():
        try:
            omega = parse_omega(flask.request.get_json(silent=True), len(node.objectives))
        except ValueError as e:
            return flask.jsonify(error=str(e)), 400
        verdict = node.request_preference(omega)
        if verdict is None:
            return flask.jsonify(error=f"no verdict from the sim within {VERDICT_WAIT_S:g} s (is it running, on this "
                                 f"namespace and ROS_DOMAIN_ID?)", requested=omega,
                                 subscribers=node.pref_pub.get_subscription_count()), 504
        if not verdict["accepted"]:
            return flask.jsonify(error=f"the sim refused it: {verdict['reason']}", requested=omega,
                                 active=verdict["active"], verdict=verdict), 422
        return flask.jsonify(accepted=True, requested=omega, active=verdict["active"], verdict=verdict)

    return app


def local_names(bind: str, port: int, allow: list[str]) -> tuple[set[str], set[str]]:
    """(Host values, Origin values) allowed beyond this server's own (host_names: the address a request arrived
    on): every --allow-origin URL's."""
    hosts, origins = set(), set()
    for url in allow:
        parts = urlsplit(url)
        if parts.scheme not in ("http", "https") or not parts.netloc:
            raise MomaError(f"--allow-origin {url!r}: give a URL such as http://robot.local:{port}")
        origins.add(f"{parts.scheme}://{parts.netloc}")
        hosts.add(parts.netloc)
    return hosts, origins


def read_token(args) -> str | None:
    if args.token and args.token_file:
        raise MomaError("give --token or --token-file, not both")
    if args.token_file:
        try:
            token = Path(args.token_file).read_text().strip()
        except OSError as e:
            raise MomaError(f"--token-file {args.token_file}: {e.strerror}") from None
    else:
        token = args.token
    if token is not None and (len(token) < 16 or not token.isprintable() or " " in token):
        raise MomaError("the token must be at least 16 printable characters without spaces")
    return token


def main(argv=None) -> int:
    p = argparse.ArgumentParser(prog="moma-dashboard", description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    add_bundle(p, "the bundle the stack runs (its front and objectives)")
    p.add_argument("--namespace", default=graph.DEFAULT_NAMESPACE, help="ROS namespace of the stack (moma-stack up --namespace)")
    p.add_argument("--bind", default="127.0.0.1", help="address to listen on (default: this machine only)")
    p.add_argument("--port", type=int, default=8080, help="0 = any free port (printed)")
    p.add_argument("--allow-origin", action="append", default=[], metavar="URL",
                   help="also accept requests for/from this origin (e.g. http://robot.local:8080); repeatable")
    p.add_argument("--token-file", metavar="FILE", help="a file holding the bearer token every request must carry "
                   "(required with a --bind other than loopback; e.g. `openssl rand -hex 16 > FILE`)")
    p.add_argument("--token", help="the bearer token itself (visible to other users in the process list: prefer "
                   "--token-file)")
    args = p.parse_args(argv)
    bundle_of(p, args)
    try:
        token = read_token(args)
        if token is None and not is_loopback(args.bind) and args.bind != "localhost":
            raise MomaError(f"--bind {args.bind} reaches beyond this machine: give --token-file FILE (a bearer "
                            "token every request must carry)")
        manifest = bundles.read_manifest(args.bundle)
        offline = offline_front(args.bundle, manifest)
    except MomaError as e:
        print(f"moma-dashboard: error: {e}", file=sys.stderr)
        return 2
    import logging

    from werkzeug.serving import make_server
    logging.getLogger("werkzeug").setLevel(logging.WARNING)  # no line per request (the page polls)

    from rclpy.signals import SignalHandlerOptions

    from moma_ac.util import stop

    # SIGINT / SIGTERM raise KeyboardInterrupt here (caught below: exit 0); rclpy's own handlers shut the context
    # down under spin_once, which then raised RCLError ("the given context is not valid") now and then
    rclpy.init(signal_handler_options=SignalHandlerOptions.NO)
    stop.install()
    node = DashboardNode(manifest, offline, args.namespace)
    try:
        server = make_server(args.bind, args.port, None, threaded=True)
        port = server.server_port
        hosts, origins = local_names(args.bind, port, args.allow_origin)
        server.app = make_app(node, hosts, origins, port, token)
    except (OSError, MomaError) as e:
        print(f"moma-dashboard: error: {e}", file=sys.stderr)
        node.destroy_node()
        rclpy.try_shutdown()
        return 2
    threading.Thread(target=server.serve_forever, daemon=True).start()
    shown = "127.0.0.1" if args.bind in ("0.0.0.0", "::") else args.bind
    print(f"moma-dashboard: http://{shown}:{port}/ ({manifest['task_id']}, namespace {args.namespace}; "
          f"{graph.ros_environment()})", flush=True)
    try:
        while rclpy.ok():
            rclpy.spin_once(node, timeout_sec=0.1)
    except (KeyboardInterrupt, ExternalShutdownException):  # Ctrl-C: rclpy's handler shuts the context down
        pass
    finally:
        server.shutdown()
        node.destroy_node()
        rclpy.try_shutdown()
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
