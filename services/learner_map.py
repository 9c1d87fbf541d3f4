"""The learner's map as a ``learner/map`` message (pure: numpy in, a message out).

Only active neurons are listed; ``link_from``/``link_to`` and ``route`` index
into the listed neurons. The route follows the best successors from the
winner towards the goal, planned here over the links learned so far with the
learner's own costs (``somq_plan.plan_costs``, on copies: the learner is not
touched), in both phases; it is empty for configurations without replay
planning or without a goal.
"""

from __future__ import annotations

import numpy as np

from khepera.protocol import LearnerMap

from khepera.services.somq import plan as somq_plan
from khepera.services.somq.map import P, Q, SomQ

MAP_PERIOD = 1.0  # [s] of wall time between two learner/map messages


def map_message(somq: SomQ, *, stamp: float, phase: str, step: int, winner: int,
                goal: tuple[float, float] | None = None) -> LearnerMap:
    active = np.flatnonzero(somq.active)
    index = {int(j): i for i, j in enumerate(active)}
    pos = somq.metres(somq.weights[active][:, P]) if active.size else np.zeros((0, 2))
    sym = somq.links[np.ix_(active, active)]
    sym = np.triu((sym + sym.T) > 0, 1)
    frm, to = np.nonzero(sym)
    route, value = _plan(somq, winner, index, goal)
    return LearnerMap(stamp=stamp, phase=phase, step=step, neuron=tuple(int(j) for j in active),
                      x=tuple(float(v) for v in pos[:, 0]), y=tuple(float(v) for v in pos[:, 1]),
                      q=tuple(_finite(v) for v in somq.weights[active, Q]),
                      link_from=tuple(int(v) for v in frm), link_to=tuple(int(v) for v in to),
                      winner=index.get(int(winner), -1), route=route, bounds=tuple(somq.bounds),
                      value=tuple(_finite(v) for v in value[active]) if value is not None else ())


def _plan(somq: SomQ, winner: int, index: dict[int, int],
          goal: tuple[float, float] | None) -> tuple[tuple[int, ...], np.ndarray | None]:
    """(route from the winner, planned utility per neuron) towards ``goal``; ((), None) without a plan."""
    c = somq.config
    if c.planning != "replay" or goal is None:
        return (), None
    rate = somq.near_hits / np.maximum(somq.visits, 1)
    cost, succ = somq_plan.plan_costs(somq.metres(somq.weights[:, P]), somq.links, somq.active, rate, goal,
                                      c.goal_radius, c.unknown_factor, c.near_penalty)
    value = np.where(np.isfinite(cost), c.gamma_plan ** (np.where(np.isfinite(cost), cost, 0) / c.step_length), 0.0)
    if winner < 0 or not somq.active[winner]:
        return (), value
    return tuple(index[n] for n in somq_plan.route(int(winner), succ) if n in index), value


def _finite(v: float) -> float:
    return float(v) if np.isfinite(v) else 0.0


class MapThrottle:
    """True at most once per ``period`` seconds of the clock it is given (wall time)."""

    def __init__(self, period: float = MAP_PERIOD):
        self.period, self.last = period, None

    def due(self, now: float, force: bool = False) -> bool:
        if not force and self.last is not None and 0 <= now - self.last < self.period:
            return False
        self.last = now
        return True
