"""Stale wheel commands: a ``cmd/wheels`` older than the watchdog period, by its stamp, is dropped.

Where the clocks allow it, and only there:

- The learner stamps each command with the stamp of the observation it answers,
  and that stamp comes from the robot side's own clock: the driver's wall clock
  (``time.time()`` where the driver runs), the simulator's simulated seconds.
  So the driver and the sim can always age the learner's commands exactly,
  whatever host the learner runs on and however late its messages come (a
  learner stopped by SIGSTOP and resumed, a queue that backed up).
- A command published by a person or a tool (``khepera pub``) is stamped with
  the publisher's wall clock. The driver ages it correctly when both hosts keep
  their clocks in step (NTP, well under the 0.5 s watchdog); a publisher whose
  clock runs late by more than the watchdog period has every command dropped, and
  one whose clock runs early gets none dropped. The simulator's clock is simulated
  seconds from 0, so a wall-clock stamp (about 1.7e9) lies in its future: it cannot
  age such commands and takes them.
- A stamp in the receiver's future is never "stale" (a restarted sim or driver,
  whose clock went back, must still obey the running learner). A stamp of 0 (or
  less) means unstamped and is taken as fresh.

Dropped commands are counted (``stale_commands`` in the stats) and change nothing:
the watchdog keeps running from the last fresh command.
"""

from __future__ import annotations


def is_stale(stamp: float, clock: float, max_age: float) -> bool:
    """True when ``stamp`` is a real stamp more than ``max_age`` behind ``clock`` (same clock, seconds)."""
    return stamp > 0.0 and clock - stamp > max_age
