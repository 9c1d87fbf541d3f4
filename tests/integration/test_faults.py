"""Faults on loopback: a service or the router killed with SIGKILL mid-run under ``khepera up --restart``.

Each case records what it measured in the faults table of ``docs/reliability.md``, with its pass
condition (the claim the test asserts): that the watchdog fired, how long after the last wheel
command the wheels stood still (``sensors/encoders``, or the sim's pose behind the driver,
constant), until the service's liveliness token was back, until the learner stepped again.
"""

from __future__ import annotations

import os
import signal
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pytest

from khepera import protocol as P
from khepera.services.node.runtime import Bus
from khepera.services.somq.map import CONFIGS, SomQ
from khepera.services.node.zconfig import ZenohOptions
from khepera.sim.arena import load_arena
from khepera.tools.bench.episode import odom_bounds
from khepera.tools.record.info import info
from tests import reliability
from tests.integration.conftest import start_up, wait_until
from tests.integration.netns import LoggedProc, khepera

pytestmark = pytest.mark.integration

CMD_TIMEOUT = 0.5  # [s] the sim's and the driver's watchdog (default)
MARGIN = 0.5  # [s] one publish period, delivery and the watcher's own latency on a loaded machine
STOP_BOUND = CMD_TIMEOUT + MARGIN  # [s] the claim: the wheels stand still this soon after the last command
AUTOSAVE = 1.0  # [s]
QUIET = 0.1  # [s] unchanged this long (3 samples at 20 Hz, wheels at 5 ticks a sample per speed unit): still
RECOVER = 20.0  # [s] the claim: the killed service back, and the learner stepping, this soon after the kill
ROUTER_RECOVER = 30.0  # [s] the same after the router's kill: every session reconnects to the new router
ALIAS = {"record": "recorder"}  # launcher spec name -> liveliness name


@dataclass
class Watch:
    """What the test sees of the running stack, with arrival times (time.monotonic())."""

    enc: list[tuple[float, int, int]] = field(default_factory=list)
    poses: list[tuple[float, float, float, float]] = field(default_factory=list)
    cmds: list[float] = field(default_factory=list)  # arrival times of cmd/wheels
    steps: list[tuple[float, int]] = field(default_factory=list)
    alive: list[tuple[float, str, bool]] = field(default_factory=list)
    stats: dict[str, dict] = field(default_factory=dict)  # the latest counters per service

    def attach(self, bus: Bus) -> None:
        bus.subscribe(P.Encoders, lambda m, k: self.enc.append((time.monotonic(), m.left, m.right)))
        bus.subscribe(P.SimPose, lambda m, k: self.poses.append((time.monotonic(), m.x, m.y, m.theta)))
        bus.subscribe(P.WheelCommand, lambda m, k: self.cmds.append(time.monotonic()))
        bus.subscribe(P.LearnerStep, lambda m, k: self.steps.append((time.monotonic(), m.step)))
        bus.subscribe(P.Stats, lambda m, k: self.stats.__setitem__(m.service, m.counters),
                      key=f"{P.ns(bus.robot)}/stats/*")
        bus.watch_alive(lambda k, up: self.alive.append((time.monotonic(), k.rsplit("/", 1)[1], up)))

    def moving(self, samples: list, window: float = 1.0) -> bool:
        now = time.monotonic()
        recent = [s[1:] for s in samples if s[0] > now - window]
        return len(recent) > 2 and len(set(recent)) > 1

    def stopped_after(self, samples: list, since: float) -> float | None:
        """Seconds from ``since`` to the first value that then stayed for QUIET, or None (not yet)."""
        run_start, run_value = None, None
        for t, *value in [s for s in list(samples) if s[0] >= since]:
            if value != run_value:
                run_start, run_value = t, value
            elif t - run_start >= QUIET:
                return run_start - since
        return None

    def came_back(self, name: str, since: float) -> float | None:
        """Seconds from ``since`` to a new liveliness token of ``name`` (after its old one went)."""
        events = [(t, up) for t, n, up in list(self.alive) if n == name and t >= since]
        gone = next((t for t, up in events if not up), None)
        back = next((t for t, up in events if up and gone is not None and t >= gone), None)
        return None if back is None else back - since

    def steps_since(self, t: float) -> list[tuple[float, int]]:
        return [s for s in list(self.steps) if s[0] >= t]

    def last_cmd(self, t0: float) -> float | None:
        """Arrival of the last wheel command of the killed process (a restart needs over CMD_TIMEOUT)."""
        return max((t for t in list(self.cmds) if t < t0 + CMD_TIMEOUT), default=None)

    def counter(self, service: str, name: str) -> int:
        return int(self.stats.get(service, {}).get(name, 0))


def children(pid: int) -> dict[str, int]:
    """The launcher's children: spec name -> pid (from /proc)."""
    out = {}
    for d in filter(str.isdigit, os.listdir("/proc")):
        try:
            stat = Path(f"/proc/{d}/stat").read_text()
            argv = Path(f"/proc/{d}/cmdline").read_bytes().decode().split("\0")
        except OSError:
            continue
        if int(stat.rsplit(")", 1)[1].split()[1]) == pid and "khepera.tools.cli.cli" in argv:
            name = argv[argv.index("khepera.tools.cli.cli") + 3]
            out[ALIAS.get(name, name)] = int(d)
    return out


class Stack:
    """``khepera up --restart`` of a real-time stack, watched from the test's own session."""

    def __init__(self, tmp: Path, robot: list[str], names: tuple[str, ...]):
        arena = load_arena("paper")
        bounds = ",".join(f"{v:.4f}" for v in odom_bounds(arena, arena.start))
        self.map, self.mcap = tmp / "map.npz", tmp / "run.mcap"
        self.names = (*names, "odometry", "obstacles", "goals", "learner", "recorder")
        self.up, self.endpoint = start_up("--restart", *robot, "odometry", "obstacles",
                                          "goals --arena paper --at-goal continue",
                                          f"learner --map {self.map} --autosave {AUTOSAVE} --bounds={bounds}",
                                          f"record {self.mcap}")
        self.watch = Watch()
        self.bus = None

    def open(self) -> Stack:
        deadline = time.monotonic() + 30.0
        while self.bus is None:
            try:
                self.bus = Bus(ZenohOptions(connect=(self.endpoint,)))
            except ConnectionError:
                if time.monotonic() > deadline or self.up.proc.poll() is not None:
                    raise
                time.sleep(0.2)
        self.watch.attach(self.bus)
        return self

    def pid(self, name: str) -> int | None:
        return children(self.up.pid).get(name)

    def all_alive(self) -> bool:
        return set(self.names) <= {s for _, s in self.bus.alive_services(timeout=0.5)}

    def ready(self, timeout: float = 30.0) -> None:
        """Every service alive, the learner stepping and the wheels turning."""
        ok = wait_until(lambda: self.all_alive() and self.watch.steps_since(time.monotonic() - 1.0)
                        and self.watch.moving(self.watch.poses), timeout, 0.2)
        assert ok, f"the stack is not running:\n{self.up.text()[-3000:]}"

    def close(self) -> str:
        if self.bus is not None:
            self.bus.close()
        return self.up.stop(signal.SIGINT, timeout=15.0)


@pytest.fixture(scope="class")
def sim_stack(tmp_path_factory):
    stack = Stack(tmp_path_factory.mktemp("faults"), ["sim --realtime --rate 20 --arena paper --seed 1"], ("sim",))
    try:
        yield stack.open()
    finally:
        stack.close()


@pytest.fixture(scope="class")
def driver_stack(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("faults-pty")
    link = tmp / "k1.tty"
    stack = Stack(tmp, [f"sim --pty {link} --arena paper --rate 20 --seed 1", f"driver --port {link}"],
                  ("sim", "driver"))
    try:
        yield stack.open()
    finally:
        stack.close()


def kill(stack: Stack, name: str) -> tuple[int, float]:
    stack.ready()
    pid = stack.pid(name)
    assert pid, f"no {name} process under the launcher"
    t0 = time.monotonic()
    os.kill(pid, signal.SIGKILL)
    return pid, t0


def wait_back(stack: Stack, name: str, t0: float) -> tuple[float | None, float | None]:
    """(liveliness back, learner stepping again) in seconds after ``t0``, None if not within RECOVER."""
    back = wait_until(lambda: stack.watch.came_back(name, t0), RECOVER, 0.05)
    resumed = wait_until(lambda: stack.watch.steps_since(t0 + (back or 0.0)), t0 + RECOVER - time.monotonic(), 0.05)
    resumed = resumed[0][0] - t0 if resumed else None
    return back, (resumed if resumed is not None and resumed <= RECOVER else None)


def wheels_stop(stack: Stack, samples: list, t0: float) -> float | None:
    """Seconds from ``t0`` to the stop, once the stop has lasted QUIET (None: none seen)."""
    return wait_until(lambda: stack.watch.stopped_after(samples, t0), CMD_TIMEOUT + MARGIN + QUIET + 3.0, 0.05)


def watchdog_fired(stack: Stack, owner: str, before: int) -> int:
    """How many watchdog stops ``owner`` counted since ``before`` (its stats come once a second)."""
    wait_until(lambda: stack.watch.counter(owner, "watchdog_stops") > before, 5.0, 0.1)
    return stack.watch.counter(owner, "watchdog_stops") - before


def read_while_saving(path: Path, seconds: float) -> tuple[int, list[str]]:
    """Load the map file over and over while the learner autosaves it: (reads, errors)."""
    reads, bad = 0, []
    deadline = time.monotonic() + seconds
    while time.monotonic() < deadline:
        try:
            SomQ.load(path, CONFIGS["graph"])
        except Exception as exc:  # any failure means a reader saw a half-written file
            bad.append(f"{type(exc).__name__}: {exc}")
        reads += 1
        time.sleep(0.02)
    return reads, bad


def map_at_kill(s: Stack, t0: float) -> dict:
    """The map file just after the learner's kill, before the restarted learner saves over it."""
    wall = time.time()
    saved = SomQ.load(s.map, CONFIGS["graph"])  # never half-written: loads as it is
    done = [n for t, n in s.watch.steps if t < t0][-1] + 1  # learning steps of the killed learner (no map at start)
    return {"wall": wall, "age": wall - s.map.stat().st_mtime, "visits": int(saved.visits.sum()), "done": done,
            "lost": done - int(saved.visits.sum()),  # one map update per learning step
            "rate": len([t for t, _ in s.watch.steps if t0 - 2.0 < t < t0]) / 2.0}  # [steps / s]


def stop_and_back(s: Stack, name: str, samples: list, case: str, what: str, owner: str = "sim",
                  after_kill=None) -> float:
    """Kill ``name``: ``owner``'s watchdog fires, the wheels stand still within STOP_BOUND of the last command,
    the service and the learner's steps come back within RECOVER.

    The restart waits at least the launcher's first backoff (0.5 s) plus a process start, so the commands
    stop for longer than CMD_TIMEOUT: a watchdog stop must happen and be seen (the positive control).
    """
    s.ready()  # by then a previous case's watchdog stop is counted in the stats already seen
    fired0 = s.watch.counter(owner, "watchdog_stops")
    _, t0 = kill(s, name)
    if after_kill:
        after_kill(t0)
    stopped = wheels_stop(s, samples, t0)
    back, resumed = wait_back(s, name, t0)
    fired, last = watchdog_fired(s, owner, fired0), s.watch.last_cmd(t0)
    after_cmd = None if stopped is None or last is None else t0 + stopped - last
    ok = fired > 0 and after_cmd is not None and after_cmd <= STOP_BOUND and back is not None \
        and resumed is not None
    reliability.record("faults", case, f"{owner}'s watchdog fired {fired}x; {what} stood still {_fmt(stopped)} after "
                       f"the kill, {_fmt(after_cmd)} after the last command; {name} back after {_fmt(back)}, "
                       f"learner stepping again after {_fmt(resumed)}", ok,
                       claim=f"{owner}'s watchdog_stops counter rose; still (unchanged {QUIET:.1f} s) "
                       f"<= {STOP_BOUND:.2f} s after the last command (cmd_timeout {CMD_TIMEOUT} s + {MARGIN} s for "
                       f"a sample period and delivery on a loaded machine); back and stepping <= {RECOVER:.0f} s "
                       "after the kill")
    assert ok, (fired, stopped, after_cmd, back, resumed, s.up.text()[-3000:])
    return t0


def _messages(path: Path) -> int:
    """Messages in a recording that may still be written (0 if not there or not readable yet)."""
    try:
        return info(str(path))["messages"] if path.exists() else 0
    except Exception:  # a file caught mid-write: read it again later
        return 0


def _fmt(x: float | None) -> str:
    return "never" if x is None else f"{x:.2f} s"


class TestSimStack:
    """Real-time sim, odometry, obstacles, goals, learner (map, autosave 1 s) and recorder."""

    def test_killed_learner_stops_the_wheels_and_resumes_from_its_map(self, sim_stack):
        s = sim_stack
        assert wait_until(lambda: s.map.exists() and len(s.watch.steps) > 20, 20.0), "no autosave"
        reads, bad = read_while_saving(s.map, 2.5 * AUTOSAVE)  # a reader racing the autosaves
        at_kill: dict = {}
        t0 = stop_and_back(s, "learner", s.watch.enc, "SIGKILL learner (real-time sim)", "the wheels",
                           after_kill=lambda t: at_kill.update(map_at_kill(s, t)))
        loaded = s.up.find(r"\[learner.*loaded the map", since=t0)
        built_on = wait_until(lambda: s.map.stat().st_mtime > at_kill["wall"] + 0.5 and
                              SomQ.load(s.map, CONFIGS["graph"]).visits.sum() > at_kill["visits"], 10.0)
        lost, rate = at_kill["lost"], at_kill["rate"]
        ok = loaded is not None and bool(built_on) and lost <= rate * (AUTOSAVE + MARGIN) + 1 and not bad \
            and at_kill["done"] > 0
        reliability.record("faults", "SIGKILL learner: resume from the saved map",
                           f"last autosave {at_kill['age']:.2f} s before the kill; {lost} of {at_kill['done']} "
                           f"learning steps lost ({lost / max(rate, 1e-9):.2f} s at {rate:.1f} steps/s, autosave "
                           f"every {AUTOSAVE:.0f} s); {reads - len(bad)}/{reads} reads during autosaves and the file "
                           f"after the kill loaded intact; the restarted learner "
                           f"{'loaded it' if loaded else 'did NOT load it'} and its next autosave "
                           f"{'built on it' if built_on else 'did not build on it'}", ok,
                           claim=f"lost <= the steps of {AUTOSAVE + MARGIN:.1f} s + 1 (autosave period + margin); "
                           "every read during autosaves loaded; the restarted learner loaded the file and a later "
                           "autosave holds more visits")
        assert loaded is not None, s.up.text()[-3000:]
        assert built_on, "the restarted learner did not continue from the saved map"
        assert lost <= rate * (AUTOSAVE + MARGIN) + 1, (lost, rate)
        assert not bad, bad[:3]

    @pytest.mark.parametrize("name", ["odometry", "obstacles"])
    def test_killed_input_service_stops_the_wheels_and_comes_back(self, sim_stack, name):
        stop_and_back(sim_stack, name, sim_stack.watch.enc, f"SIGKILL {name} (real-time sim)",
                      "the learner got no more observations: wheels")

    def test_killed_goal_manager_leaves_the_learner_on_its_goal(self, sim_stack):
        s = sim_stack
        _, t0 = kill(s, "goals")
        back, _ = wait_back(s, "goals", t0)
        during = len([t for t, _ in s.watch.steps if t0 < t < t0 + (back or 0.0)])
        ok = back is not None and during > 0
        reliability.record("faults", "SIGKILL goals (real-time sim)",
                           f"the learner kept its latched goal and stepped on ({during} steps while goals was down); "
                           f"back after {_fmt(back)}", ok, "the wheels need not stop: the control loop is intact",
                           claim=f">= 1 learner step while goals was down; goals back <= {RECOVER:.0f} s")
        assert ok, (back, during)

    def test_killed_recorder_comes_back(self, sim_stack):
        s = sim_stack
        _, t0 = kill(s, "recorder")
        back, _ = wait_back(s, "recorder", t0)
        aside = s.mcap.with_suffix(".1.mcap")  # the restarted recorder moved the crashed file aside
        wait_until(lambda: _messages(aside) > 0 and _messages(s.mcap) > 0, 10.0, 0.2)  # the new one flushed
        kept, now = _messages(aside), _messages(s.mcap)
        ok = back is not None and kept > 0 and now > 0
        reliability.record("faults", "SIGKILL recorder (real-time sim)",
                           f"back after {_fmt(back)}; the crashed recording was kept as {aside.name} ({kept} messages, "
                           f"readable unfinished, khepera recover finishes it); the new one holds {now}", ok,
                           claim=f"back <= {RECOVER:.0f} s; the crashed file kept aside with > 0 messages; the new "
                           "recording holds > 0 within 10 s")
        assert ok, (back, kept, now, s.up.text()[-3000:])

    def test_router_restart_every_service_reconnects(self, sim_stack):
        s = sim_stack
        _, t0 = kill(s, "router")
        stopped = s.up.wait_for(r"\[sim.*stopping the wheels", 10.0, since=t0)  # its log: nothing gets through
        stopped = stopped and stopped - t0
        all_back = wait_until(s.all_alive, ROUTER_RECOVER, 0.2)
        t_all = time.monotonic() - t0
        resumed = wait_until(lambda: s.watch.steps_since(t0 + 1.0), t0 + ROUTER_RECOVER - time.monotonic(), 0.05)
        resumed = resumed[0][0] - t0 if resumed else None
        ps = LoggedProc(khepera("ps", "--connect", s.endpoint))
        ps.proc.wait(timeout=20)
        listed = {line.split("\t")[1] for _, line in ps.lines if "\t" in line}
        ok = (bool(all_back) and resumed is not None and resumed <= ROUTER_RECOVER and set(s.names) <= listed
              and stopped is not None and stopped <= STOP_BOUND)
        reliability.record("faults", "SIGKILL router, restarted on the same port by up --restart",
                           f"every service reconnected on its own: all {len(s.names)} alive again after "
                           f"{t_all:.1f} s, the sim's watchdog stopped the wheels after "
                           f"{_fmt(stopped)} (its log), learner stepping again after "
                           f"{_fmt(resumed)}; `khepera ps` lists {len(listed & set(s.names))}/{len(s.names)}", ok,
                           claim=f"the sim logged its watchdog stop <= {STOP_BOUND:.2f} s after the kill; all "
                           f"services alive and the learner stepping <= {ROUTER_RECOVER:.0f} s after it; ps lists all")
        assert ok, (stopped, all_back, resumed, listed, s.up.text()[-3000:])

    def test_killed_sim_comes_back(self, sim_stack):  # last: the sim's clock starts again
        s = sim_stack
        _, t0 = kill(s, "sim")
        back = wait_until(lambda: s.watch.came_back("sim", t0), 20.0, 0.05)
        poses = wait_until(lambda: [p for p in s.watch.poses if p[0] > t0 + 0.3], 10.0)  # none in flight by then
        unpaired = s.watch.stats.get("learner", {}).get("unpaired", 0)
        steps = wait_until(lambda: s.watch.steps_since(t0 + (back or 0.0)), 5.0, 0.05)
        resumed = steps[0][0] - t0 if steps else None
        blind = s.watch.stats.get("learner", {}).get("unpaired", 0) - unpaired  # observations it dropped meanwhile
        ok = back is not None and bool(poses)
        reliability.record("faults", "SIGKILL sim (real-time sim)",
                           f"the robot (the sim) is gone until restarted: back after {_fmt(back)}, ground truth "
                           f"again after {_fmt(poses[0][0] - t0 if poses else None)}, learner stepping again after "
                           f"{_fmt(resumed) if steps else f'over {_fmt(back + 5.0)} ({blind} observations dropped)'}",
                           ok and resumed is not None,
                           "" if steps else "the restarted sim's stamps start again at 0 and the learner drops "
                           "observations not newer than its last one (services/learner.py), so it is blind for as "
                           "long as the old sim had run",
                           claim=f"back <= {RECOVER:.0f} s, poses again <= 10 s, the learner stepping <= 5 s after "
                           "the sim is back")
        assert ok, (back, s.up.text()[-3000:])
        assert steps, f"the learner dropped the restarted sim's observations ({blind} in 5 s): stamps went back"


class TestDriverStack:
    """The sim behind a pty with the real driver on it; the driver's watchdog stops the wheels."""

    def test_killed_learner_the_driver_stops_the_wheels(self, driver_stack):
        stop_and_back(driver_stack, "learner", driver_stack.watch.poses,  # ground truth: the sim's pose
                      "SIGKILL learner (driver on the sim's pty)", "the robot", owner="driver")

    def test_killed_driver(self, driver_stack):
        s = driver_stack
        _, t0 = kill(s, "driver")
        back, resumed = wait_back(s, "driver", t0)
        settle = 0.3  # [s] the guard notices the death at once; allow for its port open and the pose stream
        cut = [(x, y) for t, x, y, _ in list(s.watch.poses) if t0 + settle < t < t0 + (back or 0.0)]
        moved = float(np.hypot(*np.subtract(cut[-1], cut[0]))) if len(cut) > 1 else 0.0  # [m]
        ok = moved < 1e-4 and len(cut) > 1
        reliability.record("faults", "SIGKILL driver (sim's pty)",
                           f"the driver's guard process sent D,0,0: the robot {'stood still' if moved < 1e-4 else f'kept driving: {moved * 100:.1f} cm'}"
                           f" from {settle} s after the kill until the restarted driver ({_fmt(back)}); learner stepping"
                           f" again after {_fmt(resumed)}", ok,
                           claim=f"moved < 0.1 mm over >= 2 poses from {settle} s after the kill until the driver "
                           f"is back; back and stepping <= {RECOVER:.0f} s")
        assert back is not None and resumed is not None and len(cut) > 1, s.up.text()[-3000:]
        assert moved < 1e-4, f"the robot kept the last wheel command while the driver was dead ({moved * 100:.1f} cm)"
