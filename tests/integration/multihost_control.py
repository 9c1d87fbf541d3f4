"""The experiment controller of the multi-host tests, run as a process on one of the hosts.

Drives the paper's experiment like ``khepera demo`` (``srv/phase learn``, then
``srv/reset`` + ``srv/goal`` + ``srv/phase test``) and prints one JSON object
per line: ``alive``, ``progress`` every 10 steps, then ``done`` with the step
counts, the arrival times of the steps and the episodes.

    python multihost_control.py --connect tcp/10.77.0.3:7447 --services sim,driver,learner \
        --learn 200 --test 100 --goal 0.5,0.2
"""

from __future__ import annotations

import argparse
import json
import sys
import time

from khepera import protocol as P
from khepera.services.node.runtime import Bus
from khepera.services.node.zconfig import ZenohOptions

STALL = 30.0  # [s] without a learner step: give up


def say(event: str, **fields) -> None:
    print(json.dumps({"event": event, "t": time.time(), **fields}), flush=True)


def wait_alive(bus: Bus, names: set[str], timeout: float) -> set[str]:
    deadline = time.monotonic() + timeout
    missing = set(names)
    while missing and time.monotonic() < deadline:
        missing -= {s for _, s in bus.alive_services(bus.robot, timeout=0.5)}
    return missing


def call(bus: Bus, request: P.Request, servers: int = 1) -> list[dict]:
    replies = bus.call(request, timeout=10.0, all_servers=servers > 1)
    if len(replies) < servers or not all(r.get("ok") for r in replies):
        raise RuntimeError(f"{request.SUFFIX} failed: {replies}")
    return replies


def start(bus: Bus, goal: tuple[float, float], goals: list[tuple[int, str]]) -> None:
    """Robot at the start, odometry origin there, the goal active again (a test run may have ended it)."""
    call(bus, P.ResetRequest(), servers=2)  # the sim's pose and the odometry origin
    new = call(bus, P.GoalRequest(x=goal[0], y=goal[1]))[0]["id"]
    deadline = time.monotonic() + 10.0  # the new goal is published (the learner gets it with us) before a step
    while (new, "active") not in goals and time.monotonic() < deadline:
        time.sleep(0.02)


def run_phase(steps: dict[str, list[float]], episodes: list[dict], phase: str, budget: int) -> None:
    done, last, seen = 0, time.monotonic(), len(episodes)  # episodes closed before this phase do not count
    while len(steps[phase]) < budget:
        time.sleep(0.05)
        n = len(steps[phase])
        if n // 10 > done // 10:
            say("progress", phase=phase, steps=n)
        if n > done:
            done, last = n, time.monotonic()
        if phase == "test" and any(e["phase"] == "test" for e in episodes[seen:]):
            return
        if time.monotonic() - last > STALL:
            raise RuntimeError(f"no learner step for {STALL:.0f} s in the {phase} phase ({n} steps)")


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("--connect", required=True)
    ap.add_argument("--services", required=True)
    ap.add_argument("--learn", type=int, default=200)
    ap.add_argument("--test", type=int, default=100)
    ap.add_argument("--goal", required=True)
    a = ap.parse_args(argv)
    goal = tuple(float(v) for v in a.goal.split(","))
    steps: dict[str, list[float]] = {"learn": [], "test": []}
    episodes: list[dict] = []
    with Bus(ZenohOptions(connect=(a.connect,))) as bus:
        bus.subscribe(P.LearnerStep, lambda m, k: steps[m.phase].append(time.time()))
        bus.subscribe(P.Episode, lambda m, k: episodes.append(P.to_dict(m)))
        goals: list[tuple[int, str]] = []
        bus.subscribe(P.Goal, lambda m, k: goals.append((m.id, m.status)))
        missing = wait_alive(bus, set(a.services.split(",")), 60.0)
        if missing:
            say("error", error=f"not alive: {sorted(missing)}")
            return 1
        say("alive")
        try:
            start(bus, goal, goals)
            call(bus, P.PhaseRequest(phase="learn"))
            run_phase(steps, episodes, "learn", a.learn)
            start(bus, goal, goals)
            call(bus, P.PhaseRequest(phase="test"))
            run_phase(steps, episodes, "test", a.test)
        except RuntimeError as exc:
            say("error", error=str(exc), learn=len(steps["learn"]), test=len(steps["test"]))
            return 1
        time.sleep(0.5)
        say("done", learn=len(steps["learn"]), test=len(steps["test"]), learn_times=steps["learn"],
            test_times=steps["test"], episodes=episodes)
    return 0


if __name__ == "__main__":
    sys.exit(main())
