"""Three hosts as network namespaces: the experiment across them, and a 5 s link outage.

Host A runs the simulated robot behind a pty with the real driver on it, host B
the learner, odometry, obstacles and goals, host C the router (on C's address),
the recorder and the experiment controller (``multihost_control.py``). The sim
runs in real time, the driver polls at 20 Hz and the learner acts on each
observation.
"""

from __future__ import annotations

import json
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from khepera.sim.arena import load_arena
from khepera.tools.bench.episode import odom_bounds, to_frame
from khepera.tools.record.info import info
from khepera.tools.record.reader import load_messages
from tests import reliability
from tests.integration.netns import LoggedProc, Network, clean_leftovers, khepera, unavailable_reason

pytestmark = [pytest.mark.integration, pytest.mark.netns]

LEARN, TEST = 150, 60  # [steps] at the driver's 20 Hz: about 10 s of running
CMD_TIMEOUT = 0.5  # [s] the driver's watchdog (default)
OUTAGE = 5.0  # [s]
LEASE = 10.0  # [s] zenoh's transport lease (default): a longer outage closes the sessions
LONG_OUTAGE = LEASE + 2.0  # [s]
MAX_SPEED = 10 * 0.008  # [m/s] the wheel limit, 10 units of 8 mm/s
A_KEYS = ("sensors/proximity", "sensors/encoders", "sim/pose")  # published on host A
CONTROL = Path(__file__).with_name("multihost_control.py")
SERVICES = "router sim driver odometry obstacles goals learner".split()


@pytest.fixture(scope="module")
def net():
    reason = unavailable_reason()
    if reason:
        pytest.skip(f"network namespaces unavailable: {reason}")
    clean_leftovers()
    network = Network(["a", "b", "c"])
    try:
        yield network
    finally:
        network.teardown()


class Stack:
    """The services on their hosts; ``run`` adds a recorder and the controller for one experiment."""

    def __init__(self, net: Network, tmp: Path):
        self.net, self.tmp = net, tmp
        arena = load_arena("paper")
        self.goal = to_frame(arena.start, arena.goal)
        bounds = ",".join(f"{v:.4f}" for v in odom_bounds(arena, arena.start))
        self.endpoint = f"tcp/{net.address('c')}:7447"
        z = ["--connect", self.endpoint]
        link = str(tmp / "k1.tty")
        self.procs = {
            "router": net.run_in("c", khepera("router", "--listen", self.endpoint)),
            "sim": net.run_in("a", khepera("sim", *z, "--pty", link, "--arena", "paper", "--rate", "20")),
            "driver": net.run_in("a", khepera("driver", *z, "--port", link)),
            "odometry": net.run_in("b", khepera("odometry", *z)),
            "obstacles": net.run_in("b", khepera("obstacles", *z)),
            "goals": net.run_in("b", khepera("goals", *z, "--arena", "paper", "--at-goal", "stop")),
            "learner": net.run_in("b", khepera("learner", *z, "--learn-steps", str(LEARN), "--test-steps", str(TEST),
                                               "--wait", f"--bounds={bounds}")),
        }

    def start_run(self, name: str) -> tuple[LoggedProc, LoggedProc, Path]:
        out = self.tmp / f"{name}.mcap"
        recorder = self.net.run_in("c", khepera("record", "--connect", self.endpoint, str(out), "--arena", "paper"))
        names = ",".join([*SERVICES[1:], "recorder"])
        control = self.net.run_in("c", [sys.executable, str(CONTROL), "--connect", self.endpoint, "--services", names,
                                        "--learn", str(LEARN), "--test", str(TEST),
                                        "--goal", f"{self.goal[0]},{self.goal[1]}"])
        return control, recorder, out

    def finish(self, control: LoggedProc, recorder: LoggedProc) -> dict:
        control.proc.wait(timeout=120)
        recorder.stop()
        events = [json.loads(line) for _, line in control.lines if line.startswith("{")]
        done = next((e for e in events if e["event"] == "done"), None)
        assert done is not None, f"the experiment did not complete:\n{control.text()}\n{self.logs()}"
        return done

    def logs(self) -> str:
        return "\n".join(f"--- {n}\n{p.text()[-1500:]}" for n, p in self.procs.items())


@pytest.fixture(scope="module")
def stack(net, tmp_path_factory):
    return Stack(net, tmp_path_factory.mktemp("multihost"))


def test_the_experiment_runs_across_three_hosts(stack):
    control, recorder, out = stack.start_run("clean")
    done = stack.finish(control, recorder)
    assert done["learn"] == LEARN and 0 < done["test"] <= TEST, done
    d = info(str(out))
    topics = {c["topic"].split("/", 2)[2]: c for c in d["channels"]}
    assert all(topics[k]["count"] > 0 for k in A_KEYS), topics.keys()  # host A reached the recorder on C
    assert topics["learner/step"]["count"] >= LEARN and topics["cmd/wheels"]["count"] > LEARN
    assert d["finished"] and d["gaps"] == 0, [(c["topic"], c["gaps"]) for c in d["channels"] if c["gaps"]]


def _arrival_gaps(msgs: dict[str, list[dict]], key: str) -> tuple[float, float]:
    """Largest interval between arrivals [s] and largest arrival delay after the stamp [s] of one key."""
    rows = msgs[f"khepera/k1/{key}"]
    arrival = np.array([m["_log_time"] for m in rows])
    delay = arrival - np.array([m["stamp"] for m in rows])
    return float(np.diff(arrival).max()), float((delay - np.median(delay)).max())


def _ground_truth(poses: list[dict], cut: float, back: float) -> tuple[int, int, float, float]:
    """The sim's poses around an outage from wall time ``cut`` to ``back``.

    (poses published during it after the watchdog had time to act, of which moving; distance [m] from the last
    pose before that to the first one published after the outage; the most the robot could drive [m] outside
    the outage in between).
    """
    poses = sorted(poses, key=lambda p: p["stamp"])
    offset = np.median([p["_log_time"] - p["stamp"] for p in poses])  # [s] wall clock - sim clock
    settle, end = cut - offset + CMD_TIMEOUT + 0.3, back - offset  # [s] sim time; watchdog, a poll, settling
    during = [p for p in poses if settle < p["stamp"] < end]
    moving = sum(1 for p, q in zip(during, during[1:]) if abs(q["x"] - p["x"]) + abs(q["y"] - p["y"]) > 1e-5)
    before = [p for p in poses if p["stamp"] <= settle][-1]
    after = next(p for p in poses if p["stamp"] >= end)
    across = float(np.hypot(after["x"] - before["x"], after["y"] - before["y"]))
    allowed = MAX_SPEED * (CMD_TIMEOUT + 0.3 + after["stamp"] - end) + 0.01
    return len(during), moving, across, allowed


def _record_outage(outage: float, m: dict, ok: bool) -> None:
    beyond = outage > LEASE
    reliability.record(
        "faults", f"link A-C down {outage:.0f} s (netns)" + (", beyond the 10 s zenoh lease" if beyond else ""),
        f"driver watchdog D,0,0 {m['stop_after']:.2f} s after the cut; ground truth: {m['during']} poses of the cut "
        f"seen, {m['moving']} moving, {m['across'] * 100:.1f} cm moved across it (at most {m['allowed'] * 100:.1f} cm "
        f"outside it); learner resumed ({m['resumed']} steps after the link came back; run completed: "
        f"{m['learn']} learn + {m['test']} test steps); recording: {m['gap']:.1f} s arrival gap on host A's keys, "
        f"delays up to {m['delay']:.1f} s, {m['lost']} seq gaps on them", ok,
        "the sessions of host A expired and reconnected; the lost messages are counted as seq gaps" if beyond else
        "no message lost: TCP held them and delivered them late; the gap shows as arrival time (log_time) against "
        "stamp (publish_time), while `khepera info` counts only seq gaps",
        claim=f"driver watchdog D,0,0 <= {CMD_TIMEOUT + 0.5:g} s after the cut; no pose moving during the cut (from "
        "the watchdog + 0.3 s) and across it no more than the speed limit allows outside it; > 20 learner steps "
        "after it and the run completed; the recording shows the outage (arrival gap > outage - 1 s"
        + (", seq gaps > 0)" if beyond else ")"))


def _outage_measures(stack: Stack, out: Path, done: dict, down: float, cut: float, back: float) -> dict:
    stopped = stack.procs["driver"].find(r"no cmd/wheels for .* stopping", since=down)
    msgs = load_messages(str(out))
    during, moving, across, allowed = _ground_truth(msgs["khepera/k1/sim/pose"], cut, back)
    gaps = [_arrival_gaps(msgs, k) for k in A_KEYS]
    seq = {c["topic"].split("/", 2)[2]: c["gaps"] for c in info(str(out))["channels"]}
    return {"stop_after": stopped - down if stopped else float("inf"), "during": during, "moving": moving,
            "across": across, "allowed": allowed, "learn": done["learn"], "test": done["test"],
            "resumed": len([t for t in done["learn_times"] + done["test_times"] if t > back]),
            "gap": min(g for g, _ in gaps), "delay": max(d for _, d in gaps), "lost": sum(seq[k] for k in A_KEYS)}


@pytest.mark.parametrize("outage", [OUTAGE, LONG_OUTAGE], ids=["5s", "beyond-the-lease"])
def test_a_link_down_stops_the_wheels_and_the_run_goes_on(stack, outage):
    control, recorder, out = stack.start_run(f"outage-{outage:.0f}")
    assert control.wait_for(r'"phase": "learn", "steps": [6-9]\d', 60.0), control.text() + stack.logs()
    stack.net.link("a", up=False)
    down, cut = time.monotonic(), time.time()
    time.sleep(outage)
    stack.net.link("a", up=True)
    back = time.time()
    done = stack.finish(control, recorder)
    m = _outage_measures(stack, out, done, down, cut, back)
    honest = m["gap"] > outage - 1.0 and (m["lost"] > 0 or outage < LEASE)  # the recording shows the outage
    still = m["moving"] == 0 and m["across"] <= m["allowed"]
    ok = m["stop_after"] <= CMD_TIMEOUT + 0.5 and still and m["resumed"] > 20 and done["learn"] == LEARN and honest
    _record_outage(outage, m, ok)
    assert m["stop_after"] <= CMD_TIMEOUT + 0.5, stack.procs["driver"].text()
    assert still, ("the robot moved while cut off", m)
    assert m["resumed"] > 20 and done["learn"] == LEARN, m  # steps of this run after the outage
    assert honest, m
