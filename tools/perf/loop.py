"""``khepera perf`` section: the full control loop through separate processes.

sim (lockstep) -> odometry and obstacles -> learner -> sim, each its own
process on loopback through an embedded router, against the same cores
stepped in one process without zenoh (the baseline). The per-step overhead of
the distribution is compared with one real serial cycle (N + H + D at 38400
baud, 8N2: about 25 ms), the time the real robot costs per step anyway.
"""

from __future__ import annotations

import threading
import time

from khepera import protocol as P
from khepera.services.node.zconfig import ZenohOptions
from khepera.tools.launcher import ServiceSpec

SERIAL_CYCLE = 0.025  # [s] N + H + D round trips at 38400 baud, 8N2


def in_process_steps_per_s(steps: int, arena: str = "paper", config: str = "graph") -> float:
    """The same sim, odometry, obstacle, goal and learner cores on the in-process bus, no zenoh."""
    from khepera.services.goals import GoalConfig, GoalCore, goal_list, to_start_frame
    from khepera.services.node.inprocess import InProcessBus
    from khepera.services.learner import LearnerConfig, LearnerCore
    from khepera.services.obstacles import ObstacleCore
    from khepera.services.odometry import OdometryCore
    from khepera.sim.arena import load_arena
    from khepera.sim.service import SimConfig, SimCore
    from khepera.tools.bench.episode import odom_bounds

    a = load_arena(arena)
    sim = SimCore(SimConfig(arena=arena))
    goals = GoalCore(GoalConfig(at_goal="continue"), source=goal_list([to_start_frame(a.goal, a.start)]))
    learner = LearnerCore(LearnerConfig(algorithm=config, bounds=odom_bounds(a, a.start)))
    bus = InProcessBus([goals, sim, OdometryCore(), ObstacleCore(), learner], guard=False)
    bus.advance(sim.config.idle_period + 0.1)  # the goal, then the sim's first observation
    t0 = time.perf_counter()
    for _ in range(steps):
        bus.advance(0.1)
        bus.run(until=lambda m: isinstance(m, P.SimPose))
    return steps / (time.perf_counter() - t0)


def distributed_steps_per_s(steps: int, arena: str = "paper", config: str = "graph",
                            mode: str = "client") -> tuple[float, dict[str, float]]:
    """Steps per second of the loop through the processes, and each process's CPU time per step [s]
    (user + system from ``/proc``, over the whole phase): where the time of a step goes.

    ``mode``: the services' zenoh mode, as ``khepera up --mode`` gives it: ``client`` (every message through
    the router, which enforces an access policy) or ``peer`` (the router only introduces them; data goes
    peer to peer, so a router's access policy does not apply to it)."""
    from khepera.services.node.runtime import Bus
    from khepera.tools.cli.demo import call_ok, wait_alive
    from khepera.tools.perf.fleet import cpu_seconds
    from khepera.tools.cli.up import start_stack

    specs = [ServiceSpec("sim", "sim", ["--arena", arena]), ServiceSpec("odometry", "odometry"),
             ServiceSpec("obstacles", "obstacles"), ServiceSpec("goals", "goals", ["--arena", arena]),
             ServiceSpec("learner", "learner", ["--config", config, "--wait", "--learn-steps", str(steps)])]
    launcher, endpoint = start_stack(specs, ZenohOptions(mode=mode), restart=False, log_level="warning",
                                     router_port=0)
    stamps: list[float] = []
    done = threading.Event()

    def on_step(msg, key):
        stamps.append(time.perf_counter())
        if len(stamps) >= steps:
            done.set()

    try:
        launcher.start()
        with Bus(ZenohOptions(connect=(endpoint,))) as bus:
            bus.subscribe(P.LearnerStep, on_step)
            wait_alive(bus, ("sim", "odometry", "obstacles", "goals", "learner"))
            time.sleep(1.5)  # the latched goal reaches the learner
            pids = {name: c.proc.pid for name, c in launcher.children.items()}
            cpu0 = {name: cpu_seconds(pid) for name, pid in pids.items()}
            call_ok(bus, P.PhaseRequest(phase="learn"))
            done.wait(120.0)
            cpu = {name: (cpu_seconds(pid) - cpu0[name]) / max(len(stamps), 1) for name, pid in pids.items()}
    finally:
        launcher.stop()
    warm = len(stamps) // 10  # skip the start (first idle step, caches)
    return (len(stamps) - 1 - warm) / (stamps[-1] - stamps[warm]), cpu


def measure(quick: bool = False) -> list[dict]:
    steps = 300 if quick else 1000
    local = in_process_steps_per_s(steps)
    dist, cpu = distributed_steps_per_s(steps)
    peers, peer_cpu = distributed_steps_per_s(steps, mode="peer")
    overhead = 1.0 / dist - 1.0 / local  # [s] per step
    total = sum(cpu.values())
    where = ", ".join(f"{name} {t * 1e6:.0f}" for name, t in sorted(cpu.items(), key=lambda kv: -kv[1]))
    return [
        {"figure": "CPU per step, all processes", "value": total * 1e6, "baseline": 1e6 / local, "unit": "us",
         "note": f"us per step: {where}; baseline: one process's wall time per step"},
        {"figure": "control loop, separate processes", "value": dist, "baseline": local, "unit": "step/s",
         "note": f"{steps} lockstep steps; baseline: the same cores in one process"},
        {"figure": "control loop, services as peers", "value": peers, "baseline": local, "unit": "step/s",
         "note": f"khepera up --mode peer: no router hop (router {peer_cpu.get('router', 0.0) * 1e6:.0f} us a step); "
                 "a router's access policy does not apply between peers"},
        {"figure": "per-step overhead / serial cycle", "value": overhead * 1e3, "baseline": SERIAL_CYCLE * 1e3,
         "unit": "ms", "note": "distribution cost per step vs N + H + D at 38400 baud 8N2"},
    ]
