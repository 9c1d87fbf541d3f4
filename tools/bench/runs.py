"""Bench tasks: one (protocol, arena, policy, seed) run -> test legs with metrics (runs in a worker).

A policy is a SomQConfig name (``CONFIGS``, or a variant handed in), the same
name with ``@0`` (tested with no learning: ``graph@0``), or a baseline. Every
policy runs inside ``LearnerCore`` on the in-process bus (``bench_episode.Stack``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import lru_cache

import numpy as np

from khepera.services.somq.map import CONFIGS, SomQ
from khepera.services.somq.config import SomQConfig
from khepera.sim.arena import load_arena
from khepera.services.robot.constants import BODY_RADIUS

from khepera.tools.bench import baselines

from khepera.tools.bench import planner
from khepera.tools.bench.episode import Conditions, Stack, odom_bounds, run_learning, run_test, to_frame

BASELINES = ("random", "avoid", "walk", "reactive", "tabq", "planner")
LEARNING_BASELINES = ("tabq",)
UNTRAINED = "@0"  # suffix: the configuration tested with 0 learning steps
TRAP_ARENAS = ("u_trap", "long_wall", "zigzag")  # where go-to-goal steering with avoidance fails
FOLLOW_MARGIN = 0.012  # [m] extra clearance of the path the planner baseline follows


@dataclass(frozen=True)
class Task:
    protocol: str  # "fixed" (the arena's goal), "changing" (random goals, held-out test goals) or "moved"
    # (learned for another goal, ``moved_goal``, tested on the arena's goal: what the learning goal is worth)
    arena: str
    policy: str  # a SomQConfig name (+ "@0"), or a baseline
    seed: int
    learn_steps: int
    test_steps: int
    config: SomQConfig | None = None  # for SOM-Q policies not in CONFIGS (ablations)
    test_goals: int = 2  # changing goals: held-out goals tested per seed (rotating through the arena's list)
    conditions: Conditions = Conditions()  # wheel bias, the odometry's wall lines and calibration, stop tolerance


def base_name(policy: str) -> str:
    return policy[: -len(UNTRAINED)] if policy.endswith(UNTRAINED) else policy


def learn_budget(task: Task) -> int:
    """Learning steps the policy gets: none for ``@0`` and for the baselines that do not learn."""
    if task.policy.endswith(UNTRAINED) or (task.policy in BASELINES and task.policy not in LEARNING_BASELINES):
        return 0
    return task.learn_steps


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


def lstar(name: str, start, goal) -> tuple[float, float]:
    """Shortest collision-free path [m] for the robot's radius: to the tolerance circle (SPL's L*), to the goal."""
    return planner.lstar(planned(name, tuple(start), tuple(goal), BODY_RADIUS), goal, arena_of(name).goal_tolerance)


def make_policy(task: Task, arena, goals):
    start = arena.start
    bounds = odom_bounds(arena, start)
    seed = task.seed * 7919 + 17
    if task.policy == "random":
        return baselines.RandomPolicy(seed)
    if task.policy == "avoid":
        return baselines.AvoidancePolicy()
    if task.policy == "walk":
        return baselines.DirectionWalk(seed)
    if task.policy == "reactive":
        return baselines.Reactive()
    if task.policy == "tabq":
        return baselines.TabularQ(seed, bounds=bounds)
    if task.policy == "planner":
        routes = [[to_frame(start, p) for p in follow_path(task.arena, start, g)] for g in goals]
        return baselines.PurePursuit(routes=routes)
    config = task.config or CONFIGS[base_name(task.policy)]
    return SomQ(config, seed=seed, bounds=bounds)


def held_out_goals(arena) -> list[tuple[float, float]]:
    return [tuple(g) for g in (arena.goals or (arena.goal,))]


def moved_goal(arena) -> tuple[float, float]:
    """The goal the "moved" protocol learns for: the held-out goal farthest from the arena's goal (the arena's
    goal itself when it has no other)."""
    a = tuple(arena.goal)
    return max(held_out_goals(arena), key=lambda g: math.dist(g, a))


def tested_goals(held: list, seed: int, k: int) -> list:
    """The ``k`` held-out goals this seed is tested on; over the seeds every goal is used equally."""
    k = min(k, len(held))
    return [held[(seed * k + i) % len(held)] for i in range(k)]


def goal_sampler(arena, rng, avoid: list, tol: float):
    """Random free goals, never within 2 tolerances of a held-out goal (changing-goals learning)."""
    def draw(_previous=None):
        while True:
            g = arena.random_free_point(rng, margin=0.035)
            if all(math.dist(g, h) > 2 * tol for h in avoid):
                return g
    return draw


def learning_goals(task: Task, arena):
    """The goal source of the learning phase (arena frame): the arena's goal, or random ones."""
    if task.protocol == "fixed":
        return lambda: tuple(arena.goal)
    if task.protocol == "moved":
        return lambda: moved_goal(arena)
    return goal_sampler(arena, np.random.default_rng(task.seed + 99991), held_out_goals(arena), arena.goal_tolerance)


def test_goals_of(task: Task, arena) -> list:
    if task.protocol in ("fixed", "moved"):
        return [tuple(arena.goal)]
    return tested_goals(held_out_goals(arena), task.seed, task.test_goals)


def build_stack(task: Task, goals=None, map_period: float = 0.0) -> Stack:
    arena = arena_of(task.arena)
    policy = make_policy(task, arena, goals or test_goals_of(task, arena))
    return Stack(arena, task.seed, policy, learning_goals(task, arena), changing=task.protocol == "changing",
                 conditions=task.conditions, map_period=map_period)


def leg_record(task: Task, leg, learn_steps: int, info: dict) -> dict:
    ls, centre = lstar(task.arena, arena_of(task.arena).start, leg.goal)
    return {
        "protocol": task.protocol, "arena": task.arena, "policy": task.policy, "seed": task.seed,
        "wheel_bias": task.conditions.wheel_bias, "learn_steps": learn_steps,
        "goal": list(leg.goal), "success": leg.success, "steps": leg.steps, "path_length": leg.path_length,
        "lstar": ls, "lstar_centre": centre, "spl": (ls / max(ls, leg.path_length)) if leg.success else 0.0,
        "contacts": leg.contacts, "takeovers": leg.takeovers, "odometry_error": leg.odometry_error,
        "stopped": leg.stopped, "stop_steps": leg.stop_steps, "stop_path_length": leg.stop_path_length,
        "stop_spl": (ls / max(ls, leg.stop_path_length)) if leg.stopped else 0.0, **info,
    }


def run_task(task: Task) -> list[dict]:
    arena = arena_of(task.arena)
    goals = test_goals_of(task, arena)
    stack = build_stack(task, goals)
    budget = learn_budget(task)
    info = run_learning(stack, budget) if budget else {}
    return [leg_record(task, run_test(stack, goal, task.test_steps), budget, info) for goal in goals]
