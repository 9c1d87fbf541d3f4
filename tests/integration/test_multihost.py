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
from khepera.tools.bench_episode import odom_bounds, to_frame
from khepera.tools.mcap_info import info
from khepera.tools.mcap_read import load_messages
from tests import reliability
from tests.integration.netns import LoggedProc, Network, clean_leftovers, khepera, unavailable_reason

pytestmark = [pytest.mark.integration, pytest.mark.netns]

LEARN, TEST = 200, 100  # [steps] at the driver's 20 Hz: about 15 s of running
CMD_TIMEOUT = 0.5  # [s] the driver's watchdog (default)
OUTAGE = 5.0  # [s]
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


def _still_while_cut(poses: list[dict], delay_floor: float = 1.0) -> tuple[int, int]:
    """(poses published during the outage, of which moving after the watchdog) from the ground truth."""
    offset = np.median([p["_log_time"] - p["stamp"] for p in poses])
    late = [p for p in poses if p["_log_time"] - p["stamp"] - offset > delay_floor]
    if not late:
        return 0, 0
    settle = late[0]["stamp"] + CMD_TIMEOUT + 0.3  # [s] watchdog plus one poll and the robot's own settling
    after = [p for p in late if p["stamp"] > settle]
    moving = sum(1 for p, q in zip(after, after[1:]) if abs(q["x"] - p["x"]) + abs(q["y"] - p["y"]) > 1e-5)
    return len(late), moving


def test_a_link_down_for_5s_stops_the_wheels_and_the_run_goes_on(stack):
    control, recorder, out = stack.start_run("outage")
    assert control.wait_for(r'"phase": "learn", "steps": [6-9]\d', 60.0), control.text() + stack.logs()
    driver = stack.procs["driver"]
    stack.net.link("a", up=False)
    down = time.monotonic()
    time.sleep(OUTAGE)
    stack.net.link("a", up=True)
    up = time.time()
    done = stack.finish(control, recorder)
    stopped = driver.find(r"no cmd/wheels for .* stopping", since=down)
    stop_after = stopped - down if stopped else float("inf")
    resumed = [t for t in done["learn_times"] + done["test_times"] if t > up]
    msgs = load_messages(str(out))
    late, moving = _still_while_cut(msgs["khepera/k1/sim/pose"])
    gaps = {k: _arrival_gaps(msgs, k) for k in A_KEYS}
    seq_gaps = {c["topic"]: c["gaps"] for c in info(str(out))["channels"]}
    worst_gap = min(g for g, _ in gaps.values())
    ok = stop_after <= CMD_TIMEOUT + 0.5 and moving == 0 and len(resumed) > 20 and worst_gap > OUTAGE - 1.0
    reliability.record(
        "faults", "link A-C down 5 s (netns)",
        f"driver watchdog D,0,0 {stop_after:.2f} s after the cut; ground truth: {late} poses sent during the cut, "
        f"robot still after the watchdog ({moving} moving); learner resumed ({len(resumed)} steps after the link "
        f"came back, run completed: {done['learn']} learn + {done['test']} test steps); recording: "
        f"{worst_gap:.1f} s arrival gap on host A's keys, delays up to {max(d for _, d in gaps.values()):.1f} s, "
        f"{sum(seq_gaps.values())} seq gaps", ok,
        "no message was lost: TCP held them and delivered them late (5 s < the 10 s zenoh lease); "
        "the gap shows as arrival time (log_time) against stamp (publish_time), `khepera info` counts only seq gaps")
    assert stop_after <= CMD_TIMEOUT + 0.5, driver.text()
    assert moving == 0, "the robot moved while cut off"
    assert len(resumed) > 20 and done["learn"] == LEARN, done
    assert worst_gap > OUTAGE - 1.0, gaps  # the recording shows the outage
