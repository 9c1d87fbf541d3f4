"""When the Braitenberg avoidance takes control of the wheels: one rule for the learners and the reactive baseline.

The paper hands control to the obstacle avoidance when an obstacle is near. In this simulator ``near`` (the
front IR sum over its threshold) fires only at contact, so the ``graph`` and ``somq`` configurations also hand
over when the avoidance vehicle turns hard or brakes (``caution_turn``, ``caution_sum``), and keep it handed
over ``avoid_hold`` steps after the last such step (docs/algorithm.md).
"""

from __future__ import annotations


class AvoidanceGate:
    """``gate(near, left, right)``: does the avoidance vehicle (wheel speeds ``left``, ``right``) drive this step?

    ``config`` is a ``SomQConfig`` (its ``caution_*`` and ``avoid_hold`` options). ``events`` counts takeovers.
    """

    def __init__(self, config):
        self.config = config
        self.hold = 0  # steps the avoidance keeps control
        self.events = 0

    def cautious(self, left: int, right: int) -> bool:
        """The avoidance vehicle turns hard or brakes: an obstacle is close though not yet 'near'."""
        c = self.config
        if c.caution_ignores_spin and left == -right:
            return False  # the vehicle's spin-in-place mode: in narrow corridors it never ends
        return (c.caution_turn > 0 and abs(left - right) >= c.caution_turn) or left + right <= c.caution_sum

    def __call__(self, near: bool, left: int, right: int) -> bool:
        if near or self.cautious(left, right):
            if self.hold == 0:
                self.events += 1
            self.hold = self.config.avoid_hold + 1
        if self.hold > 0:
            self.hold -= 1
            return True
        return False
