"""Attacks on the shipped multi-host configuration (tools/zenoh/), on loopback only.

A TLS router with mutual TLS, a user/password dictionary and the access-control
policy runs on ``tls/127.0.0.1:<free port>`` with certificates made in a tmp dir
by ``tools/zenoh/make-test-certs.sh``. Each case records what happened in the
"attacks" table of docs/reliability.md.
"""

from __future__ import annotations

import json
import math
import os
import shutil
import subprocess
import sys
import time
from dataclasses import replace
from pathlib import Path

import pytest

from khepera import protocol as P
from khepera.services.node.runtime import Bus
from khepera.services.node.zconfig import DEFAULT_ENDPOINT, DEFAULT_PORT, ZenohOptions, build_config, port_is_free
from khepera.tools.cli.certs import IDENTITIES, make_test_certs, passwords
from tests import reliability
from tests.integration.conftest import Proc, start_router, wait_for_subscriber, wait_until

pytestmark = pytest.mark.integration
HERE = Path(__file__).resolve().parent


@pytest.fixture(scope="module")
def certs(tmp_path_factory) -> Path:
    return make_test_certs(tmp_path_factory.mktemp("certs"), IDENTITIES + ("intruder",))


@pytest.fixture(scope="module")
def tls_router(certs):
    """The shipped router config, listening on loopback only; yields the endpoint clients use."""
    proc, endpoint = start_router("--zenoh-config", str(certs / "router.json5"), scheme="tls")
    yield endpoint
    proc.stop()


def as_identity(certs: Path, endpoint: str, who: str, **cfg) -> ZenohOptions:
    """Options of a client using ``who``'s shipped config; ``cfg`` overrides keys (``a__b`` is ``a/b``)."""
    extra = {"connect/timeout_ms": 1000, **{k.replace("__", "/"): v for k, v in cfg.items()}}
    return ZenohOptions(connect=(endpoint,), config_file=str(certs / f"{who}.json5"),
                        extra=tuple((k, json.dumps(v)) for k, v in extra.items()))


def refused(opts: ZenohOptions) -> tuple[bool, str]:
    try:
        Bus(opts).close()
    except ConnectionError as exc:
        return True, str(exc).split(";")[0]
    return False, "the session opened"


@pytest.mark.parametrize("how", ["--connect", "KHEPERA_CONNECT"])
def test_the_authorised_identity_connects(how, certs, tls_router, monkeypatch):
    opts = as_identity(certs, tls_router, "learner")
    if how == "KHEPERA_CONNECT":
        monkeypatch.setenv("KHEPERA_CONNECT", tls_router)
        opts = ZenohOptions(config_file=opts.config_file, extra=opts.extra)
    with Bus(opts) as bus:
        assert bus.session.zid()


@pytest.mark.parametrize("case", ["no client certificate", "certificate from another CA", "plain tcp to the TLS port"])
def test_a_client_without_our_certificate_cannot_connect(case, certs, tls_router, tmp_path):
    if case == "no client certificate":
        opts = as_identity(certs, tls_router, "learner", transport__link__tls__enable_mtls=False,
                           transport__link__tls__connect_certificate=None, transport__link__tls__connect_private_key=None)
    elif case == "certificate from another CA":
        other = make_test_certs(tmp_path / "other", ("learner",))
        opts = as_identity(certs, tls_router, "learner",
                           transport__link__tls__connect_certificate=str(other / "learner.pem"),
                           transport__link__tls__connect_private_key=str(other / "learner-key.pem"))
    else:
        opts = as_identity(certs, tls_router, "learner", connect__endpoints=[tls_router.replace("tls/", "tcp/")])
    ok, outcome = refused(opts)
    reliability.record("attacks", f"connect: {case}", "refused" if ok else outcome, ok,
                       claim="the session does not open (the authorised identity connects: test above)")
    assert ok, outcome


@pytest.mark.parametrize("case", ["wrong password", "another user's password", "unknown user"])
def test_a_client_with_a_wrong_password_cannot_connect(case, certs, tls_router):
    pw = passwords(certs)
    user, password = {"wrong password": ("learner", "not-the-password"),
                      "another user's password": ("learner", pw["odometry"]),
                      "unknown user": ("mallory", "x")}[case]
    ok, outcome = refused(as_identity(certs, tls_router, "learner", transport__auth__usrpwd__user=user,
                                      transport__auth__usrpwd__password=password))
    reliability.record("attacks", f"connect: {case} (valid certificate)", "refused" if ok else outcome, ok,
                       claim="the session does not open (the authorised identity connects: test above)")
    assert ok, outcome


@pytest.fixture(scope="module")
def tls_sim(certs, tls_router):
    """A real-time sim with the ``sim`` identity; yields (watcher bus as ``recorder``, poses, sim stats)."""
    sim = Proc(["sim", "--zenoh-config", str(certs / "sim.json5"), "--connect", tls_router,
                "--realtime", "--rate", "20", "--arena", "open", "--no-noise"])
    poses: list[P.SimPose] = []
    stats: list[P.Stats] = []
    with Bus(as_identity(certs, tls_router, "recorder")) as bus:
        bus.subscribe(P.SimPose, lambda m, k: poses.append(m))
        bus.subscribe(P.Stats, lambda m, k: stats.append(m), key=P.stats_key("sim"))
        assert wait_until(lambda: poses and stats, 20.0), sim.stop()
        yield bus, poses, stats
    sim.stop()


def _wheels_received(stats: list[P.Stats]) -> int:
    keys = stats[-1].counters.get("keys", {})
    return int(keys.get(P.key(P.WheelCommand), {}).get("received", 0))


def _still(poses: list[P.SimPose], quiet: float = 0.3) -> bool:
    """The sim's pose unchanged over the last ``quiet`` seconds of its own clock."""
    last = poses[-1]
    recent = [p for p in poses if p.stamp >= last.stamp - quiet]
    return recent[0].stamp <= last.stamp - quiet + 0.06 and all((p.x, p.y) == (last.x, last.y) for p in recent)


def _drive(opts: ZenohOptions, who: str, seconds: float = 1.0) -> None:
    with Bus(opts) as bus:
        wait_for_subscriber(bus, P.key(P.WheelCommand), 5.0)  # the router told us of the sim's subscriber (if allowed)
        for _ in range(int(seconds * 20)):
            bus.publish(P.WheelCommand(stamp=time.time(), left=8, right=8, source=who))
            time.sleep(0.05)


def _moved(poses: list[P.SimPose], since: P.SimPose) -> float:
    return math.hypot(poses[-1].x - since.x, poses[-1].y - since.y)  # [m]


DRIVERS = {  # case: (config identity, overrides, may drive)
    "odometry identity": ("odometry", {}, False),
    "authenticated identity outside the policy": ("intruder", {}, False),
    "learner certificate with odometry's password": ("learner", {"user": "odometry"}, False),
    "learner identity (control)": ("learner", {}, True),
    "operator identity (control)": ("operator", {}, True),
}


@pytest.mark.parametrize("case", list(DRIVERS))
def test_only_the_learner_and_operator_may_drive(case, certs, tls_router, tls_sim):
    who, over, allowed = DRIVERS[case]
    bus, poses, stats = tls_sim
    cfg = {}
    if "user" in over:
        cfg = {"transport__auth__usrpwd__user": over["user"],
               "transport__auth__usrpwd__password": passwords(certs)[over["user"]]}
    assert wait_until(lambda: _still(poses), 10.0, 0.05), "the robot did not stop (the sim's watchdog)"
    start, received = poses[-1], _wheels_received(stats)
    _drive(as_identity(certs, tls_router, who, **cfg), who)
    if allowed:
        wait_until(lambda: _moved(poses, start) > 0.01, 5.0)
    n = len(stats)
    wait_until(lambda: len(stats) > n + 1, 5.0)  # a stats message counted after the commands
    moved, got = _moved(poses, start), _wheels_received(stats) - received
    outcome = f"robot moved {moved * 1000:.1f} mm, sim received {got} of 20 commands"
    ok = (moved > 0.01 and got > 0) if allowed else (moved < 1e-6 and got == 0)
    reliability.record("attacks", f"put cmd/wheels: {case}", outcome, ok,
                       claim="moved > 10 mm and > 0 commands received" if allowed else
                       "moved < 0.001 mm and 0 commands received (the two control rows drive with the same code)")
    assert ok, outcome


def test_other_identities_may_not_spoof_sensors(certs, tls_router, tls_sim):
    bus, poses, stats = tls_sim
    seen: list[P.Proximity] = []
    bus.subscribe(P.Proximity, lambda m, k: seen.append(m) if m.values == (1023,) * 8 else None)
    with Bus(as_identity(certs, tls_router, "learner")) as fake:
        wait_for_subscriber(fake, P.key(P.WheelCommand), 5.0)
        received = _wheels_received(stats)
        for _ in range(10):
            fake.publish(P.Proximity(stamp=time.time(), values=(1023,) * 8))
            fake.publish(P.WheelCommand(stamp=time.time(), left=0, right=0, source="learner"))  # allowed: control
            time.sleep(0.05)
        wait_until(lambda: _wheels_received(stats) - received >= 10, 10.0, 0.1)  # behind them in the same session
    control = _wheels_received(stats) - received
    outcome = (f"{len(seen)} of 10 spoofed proximity messages delivered; {control} of 10 allowed cmd/wheels (speed 0) "
               "put by the same session in between reached the sim")
    ok = not seen and control == 10
    reliability.record("attacks", "put sensors/proximity: learner identity", outcome, ok,
                       claim="0 of 10 spoofed messages delivered while all 10 allowed puts of the same session arrive")
    assert ok, outcome


FORGERIES = {  # case: (identity, message it forges; the real sim publishes the same key)
    "stats/sim as learner": ("learner", P.Stats(service="sim", counters={"forged": 1})),
    "sim/pose as driver": ("driver", P.SimPose(x=0.123456, y=0.0, theta=0.0, collided=False)),
    "sim/pose as recorder": ("recorder", P.SimPose(x=0.123456, y=0.0, theta=0.0, collided=False)),
}


@pytest.mark.parametrize("case", list(FORGERIES))
def test_no_identity_may_publish_for_another_service(case, certs, tls_router, tls_sim):
    bus, poses, stats = tls_sim
    who, msg = FORGERIES[case]

    def forged() -> list[P.Message]:
        return [m for m in poses + stats if getattr(m, "x", None) == 0.123456 or "forged" in getattr(m, "counters", {})]

    n_poses = len(poses)
    with Bus(as_identity(certs, tls_router, who)) as fake:
        time.sleep(0.3)
        for _ in range(10):
            fake.publish(replace(msg, stamp=time.time()))
            time.sleep(0.05)
    wait_until(lambda: len(poses) > n_poses + 10, 5.0)  # the real sim's poses keep coming: the control
    outcome = f"{len(forged())} of 10 forged messages delivered; {len(poses) - n_poses} real poses meanwhile"
    ok = not forged() and len(poses) > n_poses + 10
    reliability.record("attacks", f"put {case}", outcome, ok)
    assert ok, outcome


# -- the default configuration -------------------------------------------------------------------------------------

def test_the_default_options_listen_on_loopback_only():
    assert DEFAULT_ENDPOINT == f"tcp/127.0.0.1:{DEFAULT_PORT}"
    for mode in ("client", "peer", "router"):
        s = ZenohOptions(mode=mode, connect=("tcp/127.0.0.1:1",)).settings()
        assert all("127.0.0.1" in e for e in s["listen/endpoints"]), (mode, s)
        assert s["scouting/multicast/enabled"] is False


BARE_CONFIG = '{ queries_default_timeout: 5000 }'  # sets neither listen, connect nor scouting


def test_a_config_file_without_listen_or_scouting_stays_on_loopback(tmp_path):
    bare = tmp_path / "bare.json5"
    bare.write_text(BARE_CONFIG)
    for mode, listen in (("client", []), ("peer", ["tcp/127.0.0.1:0"]), ("router", [DEFAULT_ENDPOINT])):
        conf = build_config(ZenohOptions(mode=mode, config_file=str(bare), connect=("tcp/127.0.0.1:1",)))
        assert json.loads(conf.get_json("listen/endpoints")) == listen
        assert json.loads(conf.get_json("scouting/multicast/enabled")) is False
    everywhere = tmp_path / "everywhere.json5"
    everywhere.write_text('{ listen: { endpoints: ["tcp/0.0.0.0:0"] } }')
    conf = build_config(ZenohOptions(mode="peer", config_file=str(everywhere)))
    assert json.loads(conf.get_json("listen/endpoints")) == ["tcp/0.0.0.0:0"], "a file's own listen is kept"


def _default_run(env: dict, bare: Path) -> subprocess.CompletedProcess:
    """``khepera router`` with no flags, a default client and a default peer; their sockets as JSON."""
    argv = [sys.executable, str(HERE / "default_sockets.py"), str(bare)]
    if os.geteuid() == 0 and shutil.which("unshare") and shutil.which("ip"):
        # a private network namespace: port 7447 is free there whatever else runs on this machine
        argv = ["unshare", "--net", "sh", "-c", 'ip link set lo up && exec "$@"', "sh", *argv]
    elif not port_is_free(DEFAULT_PORT):
        pytest.skip(f"port {DEFAULT_PORT} is in use and no network namespace is available")
    return subprocess.run(argv, capture_output=True, text=True, timeout=60, env=env)


def test_the_default_router_client_and_peer_listen_on_loopback_only(tmp_path):
    env = {k: v for k, v in os.environ.items() if k != "KHEPERA_CONNECT"}
    bare = tmp_path / "bare.json5"
    bare.write_text(BARE_CONFIG)
    done = _default_run(env, bare)
    assert done.returncode == 0, done.stdout + done.stderr
    found = json.loads(done.stdout.strip().splitlines()[-1])
    exposed = {who: [s for s in socks if s["listening"] and not s["loopback"]] for who, socks in found.items()}
    listening = {who: sorted(f"{s['proto']} {s['addr']}:{s['port']}" for s in socks if s["listening"])
                 for who, socks in found.items()}
    ok = not any(exposed.values()) and all(any("127.0.0.1:7447" in s for s in listening[r])
                                           for r in ("router", "router with a config file"))
    outcome = "; ".join(f"{who}: {', '.join(v) or 'none'}" for who, v in listening.items())
    reliability.record("attacks", "default configuration: listening sockets", outcome, ok,
                       "router, client and peer with no flags, then with a config file that sets neither "
                       "listen nor scouting", claim="no listening socket off loopback; both routers on 127.0.0.1:7447")
    assert ok, (exposed, listening)


def test_the_whole_stack_runs_under_the_policy(certs, tls_router, tmp_path):
    """Every service with its own identity: the loop closes, requests are answered, the recorder sees all."""
    out = tmp_path / "run.mcap"
    specs = [["sim", "--lockstep", "--arena", "paper"], ["odometry"], ["obstacles"], ["goals", "--arena", "paper"],
             ["learner", "--config", "paper", "--wait", "--map", str(tmp_path / "map.npz")], ["record", str(out)]]
    ident = {"record": "recorder"}
    procs = [Proc([s[0], "--zenoh-config", str(certs / f"{ident.get(s[0], s[0])}.json5"), "--connect", tls_router,
                   "--robot", "k2", *s[1:]]) for s in specs]  # k2: apart from the tls_sim fixture's robot
    steps: list[P.LearnerStep] = []
    try:
        with Bus(replace(as_identity(certs, tls_router, "operator"), robot="k2")) as bus:
            names = {"sim", "odometry", "obstacles", "goals", "learner", "recorder"}
            assert wait_until(lambda: {s for _, s in bus.alive_services("k2", timeout=0.5)} >= names, 30.0)
            bus.subscribe(P.LearnerStep, lambda m, k: steps.append(m))
            replies = [bus.call(P.ResetRequest(), all_servers=True), bus.call(P.PhaseRequest(phase="learn"))]
            wait_until(lambda: len(steps) >= 20, 30.0)
    finally:
        logs = [p.stop() for p in reversed(procs)]
    code, info = Proc(["info", str(out)]).wait()
    keys = ["sensors/proximity", "sensors/encoders", "cmd/wheels", "odometry", "obstacle", "goal", "learner/step",
            "sim/pose", "stats/sim"]
    missing = [k for k in keys if f"khepera/k2/{k}" not in info]
    ok = len(replies[0]) == 2 and all(r.get("ok") for rs in replies for r in rs) and len(steps) >= 20 and not missing
    outcome = f"{len(steps)} learner steps, {len(replies[0])} reset replies, keys missing in the recording: {missing}"
    reliability.record("attacks", "the whole stack under the access-control policy", outcome, ok,
                       claim="2 reset replies and every reply ok; >= 20 learner steps; every key in the recording")
    assert ok, (outcome, replies, info, logs)


# -- requests under the policy: every identity x request ----------------------------------------------------------

CALLERS = ("operator", "learner", "driver", "sim", "odometry", "obstacles", "goals", "recorder", "intruder")
REQUESTS = ("phase", "goal", "reset", "save", "load")
SPOTS = ((0.10, 0.10), (0.20, 0.20))  # [m] free points of the open arena the reset alternates between


class Watched:
    """What a watcher (the recorder's identity) sees of the k3 stack: poses, goals, stats, with arrival times."""

    def __init__(self, bus: Bus):
        self.poses: list[tuple[float, P.SimPose]] = []
        self.goals: list[tuple[float, P.Goal]] = []
        self.stats: dict[str, tuple[float, dict]] = {}
        bus.subscribe(P.SimPose, lambda m, k: self.poses.append((time.monotonic(), m)))
        bus.subscribe(P.Goal, lambda m, k: self.goals.append((time.monotonic(), m)))
        bus.subscribe(P.Stats, lambda m, k: self.stats.__setitem__(m.service, (time.monotonic(), m.counters)))

    def fresh(self, since: float, timeout: float = 5.0) -> bool:
        """A pose, a goal and the learner's and odometry's stats that all arrived after ``since``."""
        return wait_until(lambda: self.poses and self.poses[-1][0] > since and self.goals
                          and self.goals[-1][0] > since
                          and all(self.stats.get(s, (0,))[0] > since for s in ("learner", "odometry")), timeout)

    def state(self) -> dict:
        pose, goal = self.poses[-1][1], self.goals[-1][1]
        learner, odom = self.stats["learner"][1], self.stats["odometry"][1]
        return {"pose": (pose.x, pose.y), "goal": goal.id, "phase": learner["phase"], "loads": learner["loads"],
                "saves": learner["saves"], "origin_resets": odom["origin_resets"]}


@pytest.fixture(scope="module")
def k3_stack(certs, tls_router, tmp_path_factory):
    """sim, odometry, goals and a waiting learner on robot k3, each with its identity; yields (watched, map dir)."""
    maps = tmp_path_factory.mktemp("maps")
    specs = [["sim", "--realtime", "--rate", "20", "--arena", "open", "--no-noise"], ["odometry"],
             ["goals", "--goal", "0.1,0.1"], ["learner", "--config", "paper", "--wait", "--map", str(maps / "map.npz")]]
    procs = [Proc([s[0], "--zenoh-config", str(certs / f"{s[0]}.json5"), "--connect", tls_router, "--robot", "k3",
                   *s[1:]]) for s in specs]
    try:
        with Bus(replace(as_identity(certs, tls_router, "recorder"), robot="k3")) as bus:
            watched = Watched(bus)
            up = wait_until(lambda: {s for _, s in bus.alive_services("k3", timeout=0.5)} >= set(s[0] for s in specs)
                            and watched.fresh(0.0, 0.1), 40.0)
            assert up, [p.stop() for p in procs]
            yield watched, maps
    finally:
        for p in reversed(procs):
            p.stop()


def _request(what: str, before: dict, who: str) -> P.Request:
    """A request that would change ``before`` if it were carried out."""
    far = max(SPOTS, key=lambda s: math.dist(s, before["pose"]))
    return {"phase": P.PhaseRequest(phase="test" if before["phase"] == "learn" else "learn"),
            "goal": P.GoalRequest(x=0.2, y=-0.1),
            "reset": P.ResetRequest(use_pose=True, x=far[0], y=far[1]),
            "save": P.SaveRequest(path=f"probe-{who}.npz"),
            "load": P.LoadRequest(path="map.npz")}[what]


def _effect(what: str, before: dict, after: dict, req: P.Request, maps: Path, who: str) -> str:
    """'' when the request left no trace, else what it changed."""
    if what == "phase":
        return f"phase {before['phase']} -> {after['phase']}" if after["phase"] != before["phase"] else ""
    if what == "goal":
        return f"goal {before['goal']} -> {after['goal']}" if after["goal"] != before["goal"] else ""
    if what == "reset":
        moved = math.dist(before["pose"], after["pose"])
        resets = after["origin_resets"] - before["origin_resets"]
        return f"robot moved {moved * 1000:.0f} mm, odometry reset {resets}x" if moved > 1e-6 or resets else ""
    if what == "save":
        return f"wrote {req.path}" if (maps / req.path).exists() else ""
    return f"loaded {after['loads'] - before['loads']}x" if after["loads"] != before["loads"] else ""


@pytest.mark.parametrize("what", REQUESTS)
@pytest.mark.parametrize("who", CALLERS)
def test_only_the_operator_may_call_requests(who, what, certs, tls_router, k3_stack):
    """Allowed (operator): answered and carried out. Everyone else: no answer and no trace."""
    watched, maps = k3_stack
    with Bus(replace(as_identity(certs, tls_router, who), robot="k3")) as caller:
        if who == "operator" and what == "load":
            assert caller.call(P.SaveRequest(path="map.npz"))[0]["ok"]  # something to load
        assert watched.fresh(time.monotonic())
        before = watched.state()
        req = _request(what, before, who)
        replies = caller.call(req, timeout=3.0, all_servers=True)
    assert watched.fresh(time.monotonic())
    effect = _effect(what, before, watched.state(), req, maps, who)
    servers = sorted(r.get("service", "?") for r in replies)
    outcome = f"answered by {servers or 'nobody'}; {effect or 'nothing changed'}"
    if who == "operator":
        expect = {"phase": ["learner"], "goal": ["goals"], "reset": ["odometry", "sim"], "save": ["learner"],
                  "load": ["learner"]}[what]
        ok = servers == expect and all(r["ok"] for r in replies) and bool(effect)
    else:
        ok = not replies and not effect
    reliability.record("attacks", f"srv/{what} called as {who}", outcome, ok)
    assert ok, (outcome, replies)


IMPOSTORS = ("recorder", "learner", "sim", "intruder")


@pytest.mark.parametrize("who", IMPOSTORS)
def test_no_identity_can_answer_for_another_service(who, certs, tls_router, k3_stack):
    """A queryable on srv/goal declared by anyone but ``goals`` is never asked; the operator hears goals only."""
    asked: list[P.Request] = []
    with Bus(replace(as_identity(certs, tls_router, who), robot="k3")) as impostor:
        impostor.serve(P.GoalRequest, lambda req: asked.append(req) or {"id": 99, "x": 0.0, "y": 0.0})
        time.sleep(0.5)  # let the router see the queryable (if it lets it through)
        with Bus(replace(as_identity(certs, tls_router, "operator"), robot="k3")) as operator:
            replies = operator.call(P.GoalRequest(x=0.05, y=0.05), all_servers=True)
    servers = sorted(r.get("service", "?") for r in replies)
    ok = servers == ["goals"] and not asked  # goals answering is the control: the request itself went through
    reliability.record("attacks", f"answer srv/goal as {who}",
                       f"operator got answers from {servers}; the impostor was asked {len(asked)}x", ok)
    assert ok, (servers, asked)


@pytest.mark.parametrize("who", IMPOSTORS)
def test_no_identity_can_hold_another_services_token(who, certs, tls_router):
    """A fake ``alive/driver`` (no driver runs) is not seen; a token of one's own name is (the control)."""
    own = who
    with Bus(replace(as_identity(certs, tls_router, who), robot="k9")) as impostor:
        impostor.alive("driver")
        impostor.alive(own)
        with Bus(replace(as_identity(certs, tls_router, "operator"), robot="k9")) as operator:
            wait_until(lambda: operator.alive_services("k9", timeout=0.5), 3.0)
            seen = {s for _, s in operator.alive_services("k9", timeout=1.0)}
    expect_own = who != "intruder"  # outside the policy: not even its own token
    ok = "driver" not in seen and (own in seen) == expect_own
    reliability.record("attacks", f"liveliness token alive/driver as {who}", f"operator sees {sorted(seen)}", ok)
    assert ok, seen
