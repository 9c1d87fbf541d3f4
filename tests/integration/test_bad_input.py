"""Bad input everywhere under a full running stack: every subscribed key and every service flooded with junk.

``khepera up`` runs the sim in real time (no noise, so a robot that is told
nothing stands exactly still), odometry, obstacles, goals, a waiting learner
and the recorder on a random loopback port. A flood publisher in the test
(``BLOCK`` congestion control, so nothing is lost on the way and the counts
can be exact) sends thousands of payloads per key that fail validation
(``tests/integration/junk.py``: seeded and hypothesis-drawn). Each receiving
service must count every one in ``stats/<service>`` and act on none.
"""

from __future__ import annotations

import math
import statistics
import time

import pytest
import zenoh

from khepera import protocol as P
from khepera.protocol import graph
from khepera.services.node.runtime import Bus
from khepera.services.node.zconfig import ZenohOptions
from tests import reliability
from tests.integration.conftest import start_up, wait_until
from tests.integration.netns import LoggedProc
from tests.integration.junk import huge_junk, hypothesis_junk, is_invalid, seeded_junk

pytestmark = [pytest.mark.integration, pytest.mark.timeout(240)]

SERVICES = ("sim", "odometry", "obstacles", "goals", "learner", "recorder")
CORES = SERVICES[:-1]  # the recorder takes every key; the cores are what bad input must not crash
SUBSCRIBERS = {cls: tuple(s for s in graph.subscribers(cls) if s in CORES) for cls in P.TOPICS}  # protocol/graph.py
SUBSCRIBERS = {cls: svcs for cls, svcs in SUBSCRIBERS.items() if svcs}
# the cores' requests; srv/params (served by every runner) has no field to corrupt: any map is a valid request
SERVERS = {cls: tuple(s for s in graph.servers(cls) if s in CORES) for cls in P.REQUESTS
           if cls not in graph.RUNNER_SERVES}
PER_KEY = 1500  # seeded junk payloads per key, plus the hypothesis-drawn ones
BLOCK = zenoh.CongestionControl.BLOCK


class Stack:
    """A running ``khepera up`` and a test bus on it: latest stats per service, every sim pose."""

    def __init__(self, up: LoggedProc, endpoint: str, services: tuple[str, ...]):
        self.up, self.services, self.out = up, services, ""
        self.stats: dict[str, dict] = {}
        self.stats_n: dict[str, int] = {}  # stats messages received per service
        self.poses: list[tuple[float, P.SimPose]] = []
        try:
            self.bus = Bus(ZenohOptions(connect=(endpoint,)))
            self.bus.subscribe(P.Stats, lambda m, k: self._on_stats(m), key=f"{P.ns()}/stats/*")
            self.bus.subscribe(P.SimPose, lambda m, k: self.poses.append((time.monotonic(), m)))
            up_now = wait_until(lambda: set(services) <= self.alive(), 40.0, 0.2)
            assert up_now and wait_until(lambda: set(services) - {"recorder"} <= set(self.stats), 10.0)
            assert wait_until(lambda: self.poses, 10.0)
        except BaseException:
            raise AssertionError(f"the stack did not come up:\n{self.stop()[-3000:]}") from None

    def _on_stats(self, m: P.Stats) -> None:
        self.stats[m.service] = m.counters
        self.stats_n[m.service] = self.stats_n.get(m.service, 0) + 1

    def fresh_stats(self, service: str, timeout: float = 10.0) -> dict:
        """``service``'s counters from a stats message sent after now (the second to come: one may be in flight)."""
        n = self.stats_n.get(service, 0)
        assert wait_until(lambda: self.stats_n.get(service, 0) >= n + 2, timeout, 0.05), f"no stats from {service}"
        return self.stats[service]

    def alive(self) -> set[str]:
        return {s for _, s in self.bus.alive_services(timeout=0.5)}

    def count(self, service: str, key: str, what: str = "invalid") -> int:
        return self.stats.get(service, {}).get("keys", {}).get(key, {}).get(what, 0)

    def pose(self) -> tuple[float, float]:
        p = self.poses[-1][1]
        return p.x, p.y

    def flood(self, cls: type, payloads: list[bytes], valid: P.Message | None = None, every: int = 20) -> int:
        """Put ``payloads`` on ``cls``'s key (every other one with its schema encoding); ``valid`` every ``every``."""
        key, enc = P.key(cls), zenoh.Encoding(P.MSGPACK).with_schema(cls.SCHEMA)
        for i, payload in enumerate(payloads):
            self.bus.session.put(key, payload, encoding=enc if i % 2 else None, congestion_control=BLOCK)
            if valid is not None and i % every == 0:
                self.bus.publish(P.codec.replace(valid, stamp=time.time()))
        return len(payloads)

    def drive(self, left, right, seconds: float = 0.8, junk: list[bytes] = (), raw: tuple = ()) -> tuple[float, float]:
        """Reset, send (left, right) at 20 Hz for ``seconds`` (junk between), wait for the watchdog's stop:
        (distance [m], median speed while moving [m/s] by the sim's clock).

        The speed is what a loaded machine cannot bend: the distance grows with the time the commands took
        to send, the speed between two poses is the wheels' speed whatever the pace.
        With ``raw`` values, each command is a msgpack map with ``left = right = raw[i % len(raw)]``, unvalidated.
        """
        replies = self.bus.call(P.ResetRequest(), all_servers=True)
        assert replies and all(r["ok"] for r in replies), replies
        reset = time.monotonic()
        assert wait_until(lambda: len([t for t, _ in self.poses if t > reset]) >= 2, 10.0, 0.02), "no pose after reset"
        t0, start, n = time.monotonic(), self.pose(), int(seconds * 20)
        batch = max(1, len(junk) // max(1, n))
        for i in range(n):
            if raw:
                v = raw[i % len(raw)]
                data = {"stamp": time.time(), "seq": i, "left": v, "right": v, "source": "test"}
                self.bus.session.put(P.key(P.WheelCommand), P.codec.pack(data), congestion_control=BLOCK)
            else:
                self.bus.publish(P.WheelCommand(stamp=time.time(), left=left, right=right, source="test"))
            self.flood(P.WheelCommand, list(junk[i * batch:(i + 1) * batch]))
            time.sleep(0.05)  # the 20 Hz pace of the commands
        last = time.monotonic()
        still = wait_until(lambda: self.still_since(last, 0.3), 0.5 + 5.0, 0.05)  # the 0.5 s watchdog, then 0.3 s
        assert still, "the robot kept moving after the commands stopped"
        return math.dist(start, (still.x, still.y)), self.speed(t0)

    def still_since(self, t: float, quiet: float) -> P.SimPose | None:
        """The pose after ``t`` at which the robot then stood still for ``quiet`` seconds (sim clock), or None."""
        ps = [p for at, p in list(self.poses) if at >= t]
        run = 0
        for i in range(1, len(ps)):
            run = run if (ps[i].x, ps[i].y, ps[i].theta) == (ps[run].x, ps[run].y, ps[run].theta) else i
            if ps[i].stamp - ps[run].stamp >= quiet:
                return ps[run]
        return None

    def speed(self, since: float) -> float:
        """Median speed [m/s] over consecutive poses after ``since`` that moved, by the poses' own stamps."""
        ps = [p for t, p in list(self.poses) if t >= since]
        v = [math.dist((a.x, a.y), (b.x, b.y)) / (b.stamp - a.stamp) for a, b in zip(ps, ps[1:])
             if b.stamp > a.stamp and math.dist((a.x, a.y), (b.x, b.y)) > 1e-9]
        return statistics.median(v) if v else 0.0

    def stop(self) -> str:
        if not self.out:
            if hasattr(self, "bus"):
                self.bus.close()
            self.out = self.up.stop() or "(stopped)"
        return self.out


def start_stack(services: list[str], names: tuple[str, ...]) -> Stack:
    return Stack(*start_up(*services), names)


@pytest.fixture(scope="module")
def sim_stack(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("bad-input")
    stack = start_stack(["sim --realtime --rate 20 --arena open --no-noise", "odometry", "obstacles",
                         "goals --arena open", f"learner --wait --map-dir {tmp}", f"record {tmp / 'flood.mcap'}"],
                        SERVICES)
    yield stack
    stack.stop()


@pytest.fixture(scope="module")
def junk():
    """Per message class: seeded junk then hypothesis-drawn junk, all failing validation."""
    return {cls: list(seeded_junk(cls, PER_KEY, seed=i)) + hypothesis_junk(cls, 40)
            for i, cls in enumerate(SUBSCRIBERS)}


def test_junk_on_every_subscribed_key_is_counted_and_acted_on_by_none(sim_stack, junk):
    s = sim_stack
    before = {(svc, P.key(cls)): s.count(svc, P.key(cls)) for cls, svcs in SUBSCRIBERS.items() for svc in svcs}
    steps0, still, t0 = s.stats["learner"].get("steps", 0), s.pose(), time.monotonic()
    sent = {P.key(cls): s.flood(cls, junk[cls], valid=P.WheelCommand(left=0, right=0, source="test"))
            for cls in SUBSCRIBERS}
    seconds = time.monotonic() - t0

    def counted():
        return {k: s.count(svc, k[1]) - n for k, n in before.items() for svc in [k[0]]}

    # the claim is the exact count, not a pace: on a loaded 2-core machine the services may take a while
    wait_until(lambda: all(counted()[k] >= sent[k[1]] for k in before), 60.0, 0.2)
    got, during = counted(), [p for t, p in s.poses if t >= t0]
    moved = max(math.dist(still, (p.x, p.y)) for p in during)
    for (svc, key), n in got.items():
        reliability.record("bad input", f"junk flood on {key.split('/', 2)[2]} ({svc})",
                           f"{n} of {sent[key]} invalid samples counted by {svc}, none acted on",
                           passed=n == sent[key], detail=f"{sum(sent.values()) / seconds:.0f} msg/s over all keys",
                           claim="every junk payload counted invalid by the subscriber (exact count)")
    alive = s.alive()
    reliability.record("bad input", "junk flood: services alive", f"{len(alive & set(SERVICES))}/{len(SERVICES)} "
                       f"alive after {sum(sent.values())} junk messages in {seconds:.1f} s; robot moved "
                       f"{moved * 1000:.3f} mm under a zero command stream; {len(during)} poses published meanwhile",
                       passed=alive >= set(SERVICES) and moved < 1e-6 and s.up.proc.poll() is None,
                       claim="all services alive; moved < 0.001 mm while >= 10 poses a second came; the waiting "
                       "learner took no step")
    assert s.up.proc.poll() is None and alive >= set(SERVICES), s.stop()
    assert got == {k: sent[k[1]] for k in before}, {k: (got[k], sent[k[1]]) for k in got}
    assert moved < 1e-6 and len(during) >= 10 * seconds, (moved, len(during), seconds)
    assert s.fresh_stats("learner").get("steps", 0) == steps0  # the waiting learner took no step on junk


def test_huge_payloads_on_every_subscribed_key_are_counted(sim_stack):
    """A 0.9 MB array and a payload over the 1 MiB limit per key, put one at a time."""
    s = sim_stack
    before = {(svc, P.key(cls)): s.count(svc, P.key(cls)) for cls, svcs in SUBSCRIBERS.items() for svc in svcs}
    for cls in SUBSCRIBERS:
        for payload in huge_junk(cls):
            s.flood(cls, [payload])
            time.sleep(0.1)
    wait_until(lambda: all(s.count(svc, k) - n >= 2 for (svc, k), n in before.items()), 10.0, 0.2)
    got = {k: s.count(*k) - n for k, n in before.items()}
    reliability.record("bad input", "huge payloads on every key (0.9 MB array, over 1 MiB)",
                       f"{sum(got.values())}/{2 * len(got)} counted invalid by their subscribers",
                       passed=all(n == 2 for n in got.values()), detail=str({k[1].split('/', 2)[2]: n for k, n in got.items()
                                                                             if n != 2}),
                       claim="both huge payloads counted invalid by every subscriber; all services alive")
    assert all(n == 2 for n in got.values()), got
    assert s.alive() >= set(SERVICES)


def _query_all(bus: Bus, cls: type, payloads: list[bytes], batch: int = 25) -> list[list[dict]]:
    """Every payload as a query on cls's key (``batch`` in flight at once); the decoded replies of each."""
    key, out = P.key(cls), []
    for i in range(0, len(payloads), batch):
        pending = [bus.session.get(key, payload=p, target=zenoh.QueryTarget.ALL, timeout=10.0,
                                   consolidation=zenoh.ConsolidationMode.NONE) for p in payloads[i:i + batch]]
        out += [[P.decode_reply(r.ok.payload.to_bytes()) for r in replies if r.ok is not None] for replies in pending]
    return out


def test_junk_service_requests_get_errors_and_valid_ones_still_work(sim_stack):
    s = sim_stack
    for i, (cls, servers) in enumerate(SERVERS.items()):
        key = P.key(cls)
        payloads = list(seeded_junk(cls, 150, seed=100 + i)) + hypothesis_junk(cls, 30)
        errors0 = {svc: s.count(svc, key, "errors") for svc in servers}
        replies = _query_all(s.bus, cls, payloads)
        bad = [r for r in replies if len(r) != len(servers) or any(x["ok"] or not x.get("error") for x in r)]
        wait_until(lambda: all(s.count(svc, key, "errors") - errors0[svc] >= len(payloads) for svc in servers), 5.0)
        counted = {svc: s.count(svc, key, "errors") - errors0[svc] for svc in servers}
        reliability.record("bad input", f"junk requests on {cls.SUFFIX}",
                           f"{len(payloads) - len(bad)}/{len(payloads)} answered ok=false with an error by "
                           f"{', '.join(servers)}; counted {counted}", passed=not bad,
                           claim="every junk request answered ok=false with an error by each server, each counted")
        assert not bad, bad[:5]
        assert all(n == len(payloads) for n in counted.values()), counted
    path = "map.npz"  # a file name in the learner's --map-dir
    valid = [(P.GoalRequest(x=0.1, y=0.1), 1), (P.PhaseRequest(), 1), (P.SaveRequest(path=path), 1),
             (P.LoadRequest(path=path), 1), (P.ResetRequest(), 2)]
    answers = {type(req).__name__: s.bus.call(req, all_servers=True) for req, _ in valid}
    ok = all(len(answers[type(req).__name__]) == n and all(r["ok"] for r in answers[type(req).__name__])
             for req, n in valid)
    reliability.record("bad input", "valid requests after the junk ones", "all answered ok" if ok else str(answers),
                       passed=ok, claim="each valid request answered ok by every server")
    assert ok, answers
    assert answers["PhaseRequest"][0]["phase"] == "learn"


def test_valid_commands_among_junk_move_the_robot_as_without_junk(sim_stack, junk):
    s = sim_stack
    clean, v_clean = s.drive(5, 5)
    commands0 = s.fresh_stats("sim").get("commands", 0)  # the clean drive's commands all counted
    noisy, v_noisy = s.drive(5, 5, junk=junk[P.WheelCommand])
    commands = s.fresh_stats("sim").get("commands", 0) - commands0  # the robot stopped: all were received
    ratio = v_noisy / v_clean if v_clean else math.inf
    ok = clean > 0.03 and abs(ratio - 1) < 0.1 and commands == 16
    reliability.record("bad input", "valid cmd/wheels among junk ones (sim)",
                       f"{v_noisy * 1000:.1f} mm/s with {len(junk[P.WheelCommand])} junk commands interleaved, "
                       f"{v_clean * 1000:.1f} mm/s without (ratio {ratio:.3f}; moved {noisy * 1000:.1f} vs "
                       f"{clean * 1000:.1f} mm); sim counted {commands} commands for 16 valid", passed=ok,
                       claim="speed among junk within 10 % of the speed without (same run, sim clock); all 16 valid "
                       "commands counted; the control moved > 30 mm")
    assert clean > 0.03 and abs(ratio - 1) < 0.1, (clean, noisy, v_clean, v_noisy)
    assert commands == 16


def check_wheel_limits(s: Stack, service: str, table: str) -> None:
    """50 is clamped to the limit of 10; 1000, 3.5, NaN, "x" and true are rejected, counted, and move nothing."""
    key = P.key(P.WheelCommand)
    at_limit, v_limit = s.drive(10, 10)
    over, v_over = s.drive(50, 50)
    ratio = v_over / v_limit if v_limit else math.inf
    clamped = s.stats[service].get("cmd_clamped")
    reliability.record(table, f"cmd/wheels 50 on the {service}",
                       f"{v_over * 1000:.1f} mm/s vs {v_limit * 1000:.1f} mm/s at 10 (ratio {ratio:.3f}; moved "
                       f"{over * 1000:.1f} vs {at_limit * 1000:.1f} mm): clamped to 10"
                       + (f"; driver counted {clamped} clamped" if clamped is not None else ""),
                       passed=abs(ratio - 1) < 0.1 and at_limit > 0.06,
                       claim="speed at 50 within 10 % of the speed at the limit 10 (same run, by the poses' stamps: "
                       "unclamped would be 5x); the control at 10 moved > 60 mm")
    assert abs(ratio - 1) < 0.1 and at_limit > 0.06, (at_limit, over, v_limit, v_over)
    rejected = (1000, -1000, 3.5, math.nan, math.inf, "x", True, None)
    assert all(is_invalid(P.WheelCommand, P.codec.pack({"stamp": 0.0, "seq": 0, "left": v, "right": v}))
               for v in rejected)
    s.fresh_stats(service)
    before = s.count(service, key)
    moved, _ = s.drive(None, None, raw=rejected)
    wait_until(lambda: s.count(service, key) - before >= 16, 3.0)
    n = s.count(service, key) - before
    reliability.record(table, f"cmd/wheels 1000, -1000, 3.5, NaN, inf, 'x', true, nil on the {service}",
                       f"{n}/16 rejected and counted; robot moved {moved * 1000:.3f} mm", passed=n == 16 and moved < 1e-6,
                       claim="16/16 counted invalid; moved < 0.001 mm")
    assert n == 16 and moved < 1e-6, (n, moved)


def test_wheel_limits_on_the_sim(sim_stack):
    check_wheel_limits(sim_stack, "sim", "bad input")


def test_the_stack_survived_and_the_recorder_kept_the_junk(sim_stack, junk):
    s = sim_stack
    assert s.alive() >= set(SERVICES) and s.up.proc.poll() is None
    out = s.stop()
    assert "Traceback" not in out and "exited with code" not in out, out[-3000:]
    summary = next((line for line in out.splitlines() if " messages in " in line and " invalid, " in line), "")
    invalid = int(summary.split(" invalid, ")[0].rsplit(" ", 1)[1]) if summary else -1
    total = sum(len(v) for v in junk.values())
    reliability.record("bad input", "recorder under the junk flood", f"kept {invalid} invalid payloads raw "
                       f"(>= {total} sent on message keys); no traceback in any service log", passed=invalid >= total,
                       claim="the recorder kept >= every junk payload sent; no traceback or crash in any log")
    assert invalid >= total, summary


@pytest.fixture
def pty_stack(tmp_path):
    link = tmp_path / "k1.tty"
    stack = start_stack([f"sim --pty {link} --arena open --no-noise", f"driver --port {link}"], ("sim", "driver"))
    yield stack
    stack.stop()


def test_wheel_limits_and_junk_on_the_driver_on_a_pty(pty_stack):
    s = pty_stack
    check_wheel_limits(s, "driver", "bad input")
    key = P.key(P.WheelCommand)
    before, still = s.count("driver", key), s.pose()
    payloads = list(seeded_junk(P.WheelCommand, PER_KEY, seed=7)) + hypothesis_junk(P.WheelCommand, 40)
    s.flood(P.WheelCommand, payloads, valid=P.WheelCommand(left=0, right=0, source="test"))
    wait_until(lambda: s.count("driver", key) - before >= len(payloads), 10.0, 0.2)
    n, moved = s.count("driver", key) - before, math.dist(still, s.pose())
    wheels = s.stats["driver"].get("wheels")
    reliability.record("bad input", "junk flood on cmd/wheels (driver on a pty)",
                       f"{n} of {len(payloads)} counted invalid; wheels {wheels}; robot moved {moved * 1000:.3f} mm",
                       passed=n == len(payloads) and moved < 1e-6 and wheels == [0, 0],
                       claim="every junk payload counted invalid; wheels [0, 0]; moved < 0.001 mm")
    assert n == len(payloads) and moved < 1e-6 and wheels == [0, 0], (n, moved, wheels)
    assert s.alive() >= {"sim", "driver"}
    out = s.stop()
    assert "Traceback" not in out and "D,0,0 confirmed" in out, out[-3000:]
