"""Bench tasks: one (protocol, arena, policy, seed) run -> test legs with metrics (runs in a worker)."""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import lru_cache

import numpy as np

from khepera.services.somq import CONFIGS, SomQ
from khepera.services.somq_config import SomQConfig
from khepera.sim.arena import load_arena
from khepera.sim.constants import BODY_RADIUS

from . import baselines, planner
from .bench_episode import Stack, odom_bounds, run_learning, run_test, to_frame

BASELINES = ("random", "avoid", "tabq", "planner")
TRAP_ARENAS = ("u_trap", "long_wall", "zigzag")  # where go-to-goal steering with avoidance fails
LEARNING_BASELINES = ("tabq",)
FOLLOW_MARGIN = 0.012  # [m] extra clearance of the path the planner baseline follows


@dataclass(frozen=True)
class Task:
    protocol: str  # "fixed" (the arena's goal) or "changing" (random goals, held-out test goals)
    arena: str
    policy: str  # a SomQConfig name, or a baseline
    seed: int
    learn_steps: int
    test_steps: int
    config: SomQConfig | None = None  # for SOM-Q policies not in CONFIGS (ablations)
    test_goals: int = 2  # changing goals: held-out goals tested per seed (rotating through the arena's list)


@lru_cache(maxsize=None)
def arena_of(name: str):
    return load_arena(name)


@lru_cache(maxsize=None)
def planned(name: str, start: tuple, goal: tuple, radius: float) -> tuple:
    return tuple(planner.shortest_path(arena_of(name), start, goal, radius))


def follow_path(name: str, start, goal) -> tuple:
    """The planner baseline's route: the shortest path with the largest margin (up to FOLLOW_MARGIN) that exists."""
    for margin in (FOLLOW_MARGIN, FOLLOW_MARGIN / 2, 0.0):
        try:
            return planned(name, tuple(start), tuple(goal), BODY_RADIUS + margin)
        except ValueError:
            continue
    raise ValueError(f"no path from {start} to {goal} in {name!r}")


def lstar(name: str, start, goal) -> float:
    """Shortest collision-free path length [m] for the robot's radius."""
    return planner.path_length(planned(name, tuple(start), tuple(goal), BODY_RADIUS))


def make_policy(task: Task, arena, start, goal):
    bounds = odom_bounds(arena, start)
    seed = task.seed * 7919 + 17
    if task.policy == "random":
        return baselines.RandomPolicy(seed)
    if task.policy == "avoid":
        return baselines.AvoidancePolicy()
    if task.policy == "tabq":
        return baselines.TabularQ(seed, bounds=bounds)
    if task.policy == "planner":
        return baselines.PurePursuit([to_frame(start, p) for p in follow_path(task.arena, start, goal)])
    config = task.config or CONFIGS[task.policy]
    return SomQ(config, seed=seed, bounds=bounds)


def held_out_goals(arena) -> list[tuple[float, float]]:
    return [tuple(g) for g in (arena.goals or (arena.goal,))]


def tested_goals(held: list, seed: int, k: int) -> list:
    """The ``k`` held-out goals this seed is tested on; over the seeds every goal is used equally."""
    k = min(k, len(held))
    return [held[(seed * k + i) % len(held)] for i in range(k)]


def goal_sampler(arena, rng, avoid: list, tol: float):
    """Random free goals, never within 2 tolerances of a held-out goal (changing-goals learning)."""
    def draw(_previous):
        while True:
            g = arena.random_free_point(rng, margin=0.035)
            if all(math.dist(g, h) > 2 * tol for h in avoid):
                return g
    return draw


def run_task(task: Task) -> list[dict]:
    arena = arena_of(task.arena)
    stack = Stack(arena, seed=task.seed)
    start = stack.start
    held = held_out_goals(arena)
    goals = [tuple(arena.goal)] if task.protocol == "fixed" else tested_goals(held, task.seed, task.test_goals)
    policy = make_policy(task, arena, start, goals[0])
    learned = task.policy not in BASELINES or task.policy in LEARNING_BASELINES
    info = {}
    if learned and task.learn_steps > 0:
        if task.protocol == "fixed":
            source = lambda _prev: tuple(arena.goal)  # noqa: E731
        else:
            source = goal_sampler(arena, np.random.default_rng(task.seed + 99991), held, arena.goal_tolerance)
        info = run_learning(stack, policy, source, task.learn_steps)
    legs = []
    for goal in goals:
        if task.policy == "planner":
            policy = make_policy(task, arena, start, goal)
        leg = run_test(stack, policy, goal, task.test_steps)
        ls = lstar(task.arena, start, goal)
        legs.append({
            "protocol": task.protocol, "arena": task.arena, "policy": task.policy, "seed": task.seed,
            "goal": list(goal), "success": leg.success, "steps": leg.steps, "path_length": leg.path_length,
            "lstar": ls, "spl": (ls / max(ls, leg.path_length)) if leg.success else 0.0,
            "contacts": leg.contacts, "takeovers": leg.takeovers, **info,
        })
    return legs
