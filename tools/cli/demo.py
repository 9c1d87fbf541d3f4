"""``khepera demo``: the paper's experiment end to end, through the distributed stack.

Router, sim (lockstep), odometry, obstacles, goals, learner and recorder run as
separate processes on loopback (``khepera up`` underneath). The demo then
drives the experiment through the services' own interfaces: ``srv/phase
learn`` for the learning steps, ``srv/reset`` (robot back at the start, odometry
origin back to (0, 0)) and ``srv/goal`` (the same goal, active again), then
``srv/phase test``; it watches ``learner/step``, ``sim/pose`` and ``episode``,
prints a summary and plots the recording.
"""

from __future__ import annotations

import json
import math
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path

import click

from khepera import protocol as P
from khepera.services.node.zconfig import ZenohOptions
from khepera.services.somq.config import CONFIGS, decides
from khepera.tools.launcher import ServiceSpec

SERVICES = ("sim", "odometry", "obstacles", "goals", "learner", "recorder")


@dataclass
class Watch:
    """What the demo sees of the run (filled from zenoh callbacks)."""

    steps: dict[str, list[P.LearnerStep]] = field(default_factory=lambda: {"learn": [], "test": []})
    poses: list[tuple[str, P.SimPose]] = field(default_factory=list)
    episodes: list[P.Episode] = field(default_factory=list)
    phase: str = "learn"
    changed: threading.Event = field(default_factory=threading.Event)

    def on_step(self, msg: P.LearnerStep, key: str) -> None:
        self.steps[msg.phase].append(msg)
        self.changed.set()

    def on_pose(self, msg: P.SimPose, key: str) -> None:
        self.poses.append((self.phase, msg))

    def on_episode(self, msg: P.Episode, key: str) -> None:
        self.episodes.append(msg)
        self.changed.set()


def stack_specs(arena: str, config: str, seed: int, learn: int, test: int, out: Path, bounds) -> list[ServiceSpec]:
    b = ",".join(f"{v:.4f}" for v in bounds)
    return [
        ServiceSpec("sim", "sim", ["--arena", arena, "--seed", str(seed), "--lockstep"]),
        ServiceSpec("odometry", "odometry"),
        ServiceSpec("obstacles", "obstacles"),
        ServiceSpec("goals", "goals", ["--arena", arena, "--at-goal", "stop"]),
        ServiceSpec("learner", "learner", ["--config", config, "--seed", str(seed), "--learn-steps", str(learn),
                                           "--test-steps", str(test), "--map", str(out / "map.npz"), "--wait",
                                           "--stop-at-goal",
                                           f"--bounds={b}"]),
        ServiceSpec("recorder", "record", [str(out / "run.mcap"), "--arena", arena, "--foxglove"]),
    ]


def wait_alive(bus, names, timeout: float = 60.0, failed=lambda: False) -> None:
    deadline = time.monotonic() + timeout
    missing = set(names)
    while missing and time.monotonic() < deadline:
        if failed():
            raise click.ClickException("a service exited while the stack was starting (see its log above)")
        missing -= {s for _, s in bus.alive_services(bus.robot, timeout=0.5)}
        time.sleep(0.1)
    if missing:
        raise click.ClickException(f"services did not come up in {timeout:.0f} s: {', '.join(sorted(missing))}")


def call_ok(bus, request, *, servers: int = 1) -> list[dict]:
    replies = bus.call(request, timeout=10.0, all_servers=servers > 1)
    if len(replies) < servers or not all(r.get("ok") for r in replies):
        raise click.ClickException(f"{request.SUFFIX} failed: {replies}")
    return replies


def run_phase(watch: Watch, phase: str, budget: int, failed) -> None:
    """Progress bar until the phase's budget is spent (or, in test, an episode closes)."""
    done = 0
    last = time.monotonic()
    label = {"learn": "learning", "test": "test    "}[phase]
    with click.progressbar(length=budget, label=label, show_pos=True, file=None) as bar:
        while done < budget:
            watch.changed.wait(0.2)
            watch.changed.clear()
            n = len(watch.steps[phase])
            if n > done:
                bar.update(n - done)
                done, last = n, time.monotonic()
            if phase == "test" and any(e.phase == "test" for e in watch.episodes):
                break
            if failed():
                raise click.ClickException(f"a service died during the {phase} phase (see its log above)")
            if time.monotonic() - last > 30.0:
                raise click.ClickException(f"no learner step for 30 s in the {phase} phase")


def wait_applied(watch: Watch, stamp: float, failed, timeout: float = 30.0) -> None:
    """Until the sim has published an observation stamped ``stamp`` or later (its commands up to then applied)."""
    deadline = time.monotonic() + timeout
    while not any(p.stamp >= stamp - 1e-6 for _, p in watch.poses[-4:]):
        if failed() or time.monotonic() > deadline:
            raise click.ClickException("the sim did not apply the learner's last commands")
        time.sleep(0.05)


def _drive(bus, watch: Watch, goal_xy, learn: int, test: int, failed) -> None:
    call_ok(bus, P.PhaseRequest(phase="learn"))
    run_phase(watch, "learn", learn, failed)
    from khepera.sim.service import SimConfig

    # the last learning command and the stop after it reach the sim before the reset does (two control periods)
    wait_applied(watch, watch.steps["learn"][-1].stamp + 2 * SimConfig.control_period, failed)
    call_ok(bus, P.ResetRequest(), servers=2)  # sim back at the start; odometry origin back to (0, 0)
    watch.phase = "test"
    call_ok(bus, P.GoalRequest(x=goal_xy[0], y=goal_xy[1]))
    time.sleep(0.3)  # the new goal reaches the learner before its first test step
    call_ok(bus, P.PhaseRequest(phase="test"))
    run_phase(watch, "test", test, failed)
    time.sleep(0.5)


def summarise(watch: Watch, arena, tolerance: float) -> dict:
    """The test run judged like the bench: on the sim's ground truth; and as the goal manager saw it (odometry)."""
    from khepera.services.robot.constants import BODY_RADIUS
    from khepera.tools.bench.planner import lstar as lstar_of, path_length, shortest_path

    test = list({p.stamp: p for ph, p in watch.poses if ph == "test"}.values())  # a repeated observation once
    pts = [(p.x, p.y) for p in test]
    dists = [math.dist(p, arena.goal) for p in pts]
    reached_at = next((i for i, d in enumerate(dists) if d < tolerance), None)
    travelled = pts[: reached_at + 1] if reached_at is not None else pts
    # SPL's L*: to the circle, as in the bench (and the route's length to the goal's centre)
    lstar, shortest = lstar_of(shortest_path(arena, arena.start, arena.goal, BODY_RADIUS), arena.goal, tolerance)
    length = path_length(travelled)
    episode = next((e for e in watch.episodes if e.phase == "test"), None)
    success = reached_at is not None
    return {
        "reached": success, "test_steps": len(watch.steps["test"]),
        "steps_to_goal": reached_at, "closest_to_goal_m": round(min(dists), 4) if dists else None,
        "final_distance_m": round(dists[-1], 4) if dists else None, "tolerance_m": tolerance,
        "path_length_m": round(length, 4), "shortest_path_m": round(shortest, 4), "lstar_m": round(lstar, 4),
        "spl": round(lstar / max(lstar, length), 3) if success else 0.0,
        "test_contacts": sum(max(0, b.collisions - a.collisions) for a, b in zip(test, test[1:])),
        "avoidance_steps_test": sum(s.avoiding for s in watch.steps["test"]),
        "learn_steps": len(watch.steps["learn"]),
        "odometry_says_reached": bool(episode and episode.success),
        "odometry_steps": episode.steps if episode else None,
        # the bench's second rule: the robot stopped itself (its odometry said reached) with its centre inside
        "stopped_inside": bool(episode and episode.success) and bool(dists) and dists[-1] < tolerance,
        "goal_manager_episode": P.to_dict(episode) if episode else None,
    }


def print_summary(s: dict, arena_name: str, config: str) -> None:
    click.echo("")
    click.echo(f"== khepera demo: arena {arena_name}, learner {config}, {s['learn_steps']} learning steps ==")
    click.echo(f"what decides the action: {decides(CONFIGS[config])}")
    truth = (f"reached after {s['steps_to_goal']} steps" if s["reached"] else
             f"NOT reached: closest {s['closest_to_goal_m'] * 100:.1f} cm (tolerance {s['tolerance_m'] * 100:.0f} cm)")
    click.echo(f"test, ground truth:     {truth}; {s['test_steps']} test steps")
    odo = f"reached after {s['odometry_steps']} steps" if s["odometry_says_reached"] else "not reached"
    click.echo(f"test, robot's odometry: {odo} (what the goal manager decides on; it stops the robot there)")
    if s["final_distance_m"] is not None and s["odometry_says_reached"]:
        where = "inside" if s["stopped_inside"] else "outside"
        click.echo(f"where it stopped:       {s['final_distance_m'] * 100:.1f} cm from the goal ({where} the "
                   f"{s['tolerance_m'] * 100:.0f}-cm circle; the bench's 'stopped')")
    elif s["final_distance_m"] is not None:
        click.echo(f"where it stopped:       it did not stop itself; it ended {s['final_distance_m'] * 100:.1f} cm "
                   f"from the goal")
    click.echo(f"path length:            {s['path_length_m'] * 100:.1f} cm (shortest possible "
               f"{s['lstar_m'] * 100:.1f} cm to the circle; SPL {s['spl']:.2f})")
    click.echo(f"wall contacts in test:  {s['test_contacts']}; avoidance took over {s['avoidance_steps_test']} steps")


def _map_plot(out: Path, arena) -> list[str]:
    """The learner's saved map (``map.npz``) as ``map.png`` in the arena frame; none if it was not saved."""
    from khepera.services.somq.store import MapFileError
    from khepera.tools.record.plot_map import plot_map

    if not (out / "map.npz").exists():
        return []
    try:
        return [plot_map(str(out / "map.npz"), str(out / "map.png"), arena)]
    except MapFileError as exc:
        click.echo(f"demo: no map plot ({exc})", err=True)
        return []


@click.command("demo")
@click.option("--arena", default="paper", show_default=True, help="Shipped arena or arena file.")
@click.option("--config", "somq_config", default="graph", show_default=True,
              type=click.Choice(list(CONFIGS)),
              help="SOM-Q configuration (graph stays the default: somq does not meet its targets yet).")
@click.option("--learn-steps", type=click.IntRange(min=1), default=1000, show_default=True)
@click.option("--test-steps", type=click.IntRange(min=1), default=300, show_default=True)
@click.option("--seed", type=int, default=0, show_default=True)
@click.option("-o", "--out", "out_dir", type=click.Path(file_okay=False), default=None,
              help="Run directory [runs/demo-<time>].")
@click.option("--router-port", type=click.IntRange(0, 65535), default=None,
              help="Embedded router port (0: one the router picks) [7447 if free].")
@click.option("--quiet-services", is_flag=True, help="Do not forward the services' logs.")
def command(arena, somq_config, learn_steps, test_steps, seed, out_dir, router_port, quiet_services) -> None:
    """Learn a path in the simulator, then test it from the start: summary, plots, recording."""
    import io

    from khepera.services.node.runtime import Bus, install_stop_handlers
    from khepera.sim.arena import load_arena
    from khepera.tools.bench.episode import odom_bounds, to_frame
    from khepera.tools.record.plots import plot_recording
    from khepera.tools.cli.up import start_stack

    try:
        a = load_arena(arena)
    except (FileNotFoundError, ValueError) as exc:
        raise click.BadParameter(str(exc), param_hint="--arena") from None
    out = Path(out_dir or f"runs/demo-{time.strftime('%Y%m%d-%H%M%S')}")
    out.mkdir(parents=True, exist_ok=True)
    specs = stack_specs(arena, somq_config, seed, learn_steps, test_steps, out, odom_bounds(a, a.start))
    stop = threading.Event()
    install_stop_handlers(stop)
    launcher, endpoint = start_stack(specs, ZenohOptions(), restart=False, log_level="warning",
                                     router_port=router_port)
    if quiet_services:
        launcher.out = io.StringIO()
    click.echo(f"demo: stack on {endpoint}; run directory {out}", err=True)
    watch = Watch()
    try:
        launcher.start()
        with Bus(ZenohOptions(connect=tuple(endpoint.split(", ")))) as bus:
            bus.subscribe(P.LearnerStep, watch.on_step)
            bus.subscribe(P.SimPose, watch.on_pose)
            bus.subscribe(P.Episode, watch.on_episode)
            failed = lambda: stop.is_set() or launcher.check() is not None  # noqa: E731
            wait_alive(bus, SERVICES, failed=failed)
            _drive(bus, watch, to_frame(a.start, a.goal), learn_steps, test_steps, failed)
    except click.ClickException:
        if quiet_services:  # the services' logs were held back: their last lines say why one exited
            click.echo("\n".join(launcher.out.getvalue().splitlines()[-20:]), err=True)
        raise
    finally:
        launcher.stop()
    summary = summarise(watch, a, a.goal_tolerance)
    print_summary(summary, a.name, somq_config)
    (out / "summary.json").write_text(json.dumps(summary, indent=2) + "\n")
    for f in plot_recording(str(out / "run.mcap"), str(out), arena) + _map_plot(out, a):
        click.echo(f"plot:      {f}")
    click.echo(f"recording: {out / 'run.mcap'}  (khepera info / plot / replay)")
    click.echo(f"summary:   {out / 'summary.json'}")
