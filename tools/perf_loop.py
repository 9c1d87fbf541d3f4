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
from khepera.services.zconfig import ZenohOptions
from khepera.tools.launcher import ServiceSpec

SERIAL_CYCLE = 0.025  # [s] N + H + D round trips at 38400 baud, 8N2


def in_process_steps_per_s(steps: int, arena: str = "paper", config: str = "graph") -> float:
    """The same sim, odometry, obstacle and learner cores in one loop, no zenoh."""
    from khepera.services.learner import LearnerCore
    from khepera.services.obstacles import ObstacleCore
    from khepera.services.odometry import OdometryCore
    from khepera.sim.service import SimConfig, SimCore
    from khepera.tools.bench_episode import odom_bounds
    from khepera.services.learner import LearnerConfig
    from khepera.sim.arena import load_arena

    a = load_arena(arena)
    sim, odo, obs = SimCore(SimConfig(arena=arena)), OdometryCore(), ObstacleCore()
    learner = LearnerCore(LearnerConfig(config=config, bounds=odom_bounds(a, a.start)))
    learner.on_message(P.Goal(id=0, x=0.2, y=0.2, tolerance=0.03, status="active"), 0.0)
    msgs = sim.on_tick(0.0)
    t0 = time.perf_counter()
    for _ in range(steps):
        cmd = None
        for m in msgs:
            out = odo.on_message(m, 0.0) if isinstance(m, P.Encoders) else \
                obs.on_message(m, 0.0) if isinstance(m, P.Proximity) else []
            for o in out:
                cmd = next((c for c in learner.on_message(o, 0.0) if isinstance(c, P.WheelCommand)), cmd)
        msgs = sim.on_message(cmd or P.WheelCommand(left=0, right=0), 0.0)
    return steps / (time.perf_counter() - t0)


def distributed_steps_per_s(steps: int, arena: str = "paper", config: str = "graph") -> float:
    from khepera.services.runtime import Bus
    from khepera.tools.demo import call_ok, wait_alive
    from khepera.tools.up import start_stack

    specs = [ServiceSpec("sim", "sim", ["--arena", arena]), ServiceSpec("odometry", "odometry"),
             ServiceSpec("obstacles", "obstacles"), ServiceSpec("goals", "goals", ["--arena", arena]),
             ServiceSpec("learner", "learner", ["--config", config, "--wait", "--learn-steps", str(steps)])]
    launcher, endpoint = start_stack(specs, ZenohOptions(), restart=False, log_level="warning", router_port=None)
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
            call_ok(bus, P.PhaseRequest(phase="learn"))
            done.wait(120.0)
    finally:
        launcher.stop()
    warm = len(stamps) // 10  # skip the start (first idle step, caches)
    return (len(stamps) - 1 - warm) / (stamps[-1] - stamps[warm])


def measure(quick: bool = False) -> list[dict]:
    steps = 300 if quick else 1000
    local = in_process_steps_per_s(steps)
    dist = distributed_steps_per_s(steps)
    overhead = 1.0 / dist - 1.0 / local  # [s] per step
    return [
        {"figure": "control loop, separate processes", "value": dist, "baseline": local, "unit": "step/s",
         "note": f"{steps} lockstep steps; baseline: the same cores in one process"},
        {"figure": "per-step overhead / serial cycle", "value": overhead * 1e3, "baseline": SERIAL_CYCLE * 1e3,
         "unit": "ms", "note": "distribution cost per step vs N + H + D at 38400 baud 8N2"},
    ]
