"""What a policy sees at each control step, and the one shape every policy has: ``act(percept) -> StepResult``.

The SOM-Q learners (``map.SomQ``, ``td.SomQTD``) and the bench's baselines (``tools/bench/baselines.py``) all
take a ``Percept`` — the odometry pose, the goal, the obstacle detector's verdict and the phase — the way a
Gymnasium environment hands an agent one observation per ``step``.
"""

from __future__ import annotations

from typing import Literal, NamedTuple, Protocol

Phase = Literal["learn", "test"]


class Percept(NamedTuple):
    """One control step's input (odometry frame, SI units)."""

    x: float  # [m] odometry pose
    y: float  # [m]
    theta: float  # [rad]
    gx: float  # [m] the goal, in the same frame
    gy: float  # [m]
    near: bool  # the obstacle detector's "an obstacle is near"
    avoid_left: int  # [Khepera speed units] the Braitenberg vehicle's wheel speeds
    avoid_right: int
    phase: Phase  # "learn" or "test"
    proximity: tuple = ()  # the 8 IR readings the obstacle detector saw (empty when it does not forward them)


class Policy(Protocol):
    def act(self, p: Percept):  # -> StepResult (services/somq/map.py)
        """The wheel command and what decided it, for this step."""
        ...
