"""The driver service's logic: watchdog, clamping, polling, reconnecting.

``DriverCore`` turns ``cmd/wheels`` into D commands and polls N and H every
poll into ``sensors/proximity`` and ``sensors/encoders``. Safety (PROTOCOL.md):
the wheels get D,0,0 when commands stop for ``cmd_timeout``, on stop, and
before a reconnect gives up; speeds are clamped to ``wheel_limit``. A fault
never blocks a tick for long: a lost port or a robot that stops answering is
retried on an exponential back-off schedule kept by time, not by sleeping.

The watchdog has its own timer, independent of the poll rate: the core ticks
every ``WATCHDOG_TICK`` (or faster) and polls only when a poll is due, so a
command goes out at the next tick and the stop at the first tick after the
deadline. A poll (or a retried D) still running at the deadline is pre-empted
(``Preempted``): D,0,0 goes out first. A robot that is not answering gets a
blind D,0,0 at the deadline.
"""

from __future__ import annotations

import atexit
import logging
import math
import time
from collections.abc import Callable
from numbers import Integral
from typing import Any

from khepera.protocol import Encoders, Message, Proximity, WheelCommand

from khepera.services.node.core import Core, LogLimiter
from khepera.services.robot.link import DriverConfig, KheperaLink, LinkError, PortLost, Preempted
from khepera.services.stale import is_stale

log = logging.getLogger("khepera.driver")

RATE_SMOOTHING = 0.1  # weight of the newest poll interval in the achieved-rate average
WATCHDOG_TICK = 0.02  # [s] longest tick period: how late after its deadline the watchdog may fire


class Backoff:
    """Exponential delays: first, 2 x first, ... capped at longest."""

    def __init__(self, first: float, longest: float):
        self.first, self.longest = first, longest  # [s]
        self._next = first

    def next(self) -> float:
        delay, self._next = self._next, min(self._next * 2.0, self.longest)
        return delay

    def reset(self) -> None:
        self._next = self.first


class RateMeter:
    """Event rate [Hz] as 1 / the exponential average of the intervals (unbiased, unlike averaging 1/dt)."""

    def __init__(self, smoothing: float = RATE_SMOOTHING):
        self.smoothing = smoothing
        self._interval = 0.0  # [s] average, 0 until two events
        self._last: float | None = None

    @property
    def hz(self) -> float:
        return 1.0 / self._interval if self._interval > 0.0 else 0.0

    def tick(self, now: float) -> None:
        if self._last is not None and now > self._last:
            dt = now - self._last
            self._interval = dt if self._interval == 0.0 else self._interval + self.smoothing * (dt - self._interval)
        self._last = now

    def pause(self) -> None:
        """Forget the last event (after an outage, so the gap is not averaged in)."""
        self._last = None


def _is_int(v: Any) -> bool:
    return isinstance(v, Integral) and not isinstance(v, bool)


class DriverCore(Core):
    """cmd/wheels -> D; N, H -> sensors/proximity, sensors/encoders; one serial link."""

    name = "driver"
    inputs = (WheelCommand,)

    def __init__(self, config: DriverConfig, link: KheperaLink | None = None):
        self.config = config
        self.poll_period = 1.0 / config.poll_hz  # [s]
        self.tick_period = min(self.poll_period, WATCHDOG_TICK, config.cmd_timeout / 5.0)  # [s]
        self._poll_at: float | None = None  # [s] when the next poll is due (None: at the next tick)
        self.link = link if link is not None else KheperaLink(config)
        self.state = "new"  # new -> up; up <-> lost (port gone) / mute (robot not answering)
        self.firmware = ""
        self._pending = (0, 0)  # [pulses / 10 ms] the clamped command to apply
        self._cmd_at: float | None = None  # [s] arrival of the last command
        self._sent: tuple[int, int] | None = None  # last D confirmed by the robot
        self._sent_at = -math.inf
        self._down_since: float | None = None
        self._retry_at: float | None = None
        self._backoff = Backoff(*config.reconnect_backoff)
        self._rate = RateMeter()
        self._log_at: float | None = None
        self.polls = self.rejected = self.clamped = self.watchdog_stops = 0
        self.stale_commands = 0  # cmd/wheels older than cmd_timeout by their stamp, dropped
        self._stale_log = LogLimiter()

    # --- lifecycle ---------------------------------------------------------

    def connect(self) -> str:
        """Open the port and ask the firmware; raises PortNotFound for a port that cannot be opened.

        Call before running the service (the CLI turns PortNotFound into exit code 2);
        the first tick calls it otherwise. A robot that does not answer is not fatal:
        the core keeps retrying.
        """
        self.link.open()
        atexit.register(self._at_exit)
        try:
            self.firmware = self.link.handshake()
        except LinkError as exc:
            self._fall("lost" if isinstance(exc, PortLost) else "mute", exc, None)
            return ""
        log.info("Khepera on %s: firmware %s", self.config.port, self.firmware)
        self.state = "up"
        return self.firmware

    def on_stop(self, now: float) -> list[Message]:
        """D,0,0 (best effort) and close the port."""
        atexit.unregister(self._at_exit)
        if self.link.is_open:
            stopped = self.link.stop_wheels()
            log.info("stopping: D,0,0 %s", "confirmed" if stopped else "not confirmed")
        self.link.close(stop=False)
        self.state = "stopped"
        return []

    def _at_exit(self) -> None:
        if self.link.is_open:
            self.link.close(stop=True)

    # --- inputs ------------------------------------------------------------

    def on_message(self, msg: Message, now: float) -> list[Message]:
        if not isinstance(msg, WheelCommand):
            return []
        if not (_is_int(msg.left) and _is_int(msg.right)):
            self.rejected += 1
            log.warning("rejected cmd/wheels from %s: non-integer speeds %r, %r", msg.source, msg.left, msg.right)
            return []
        if is_stale(msg.stamp, now, self.config.cmd_timeout):  # by the driver's clock (services/stale.py)
            self.stale_commands += 1
            self._stale_log.warn(log, "stale", now, "dropped a stale cmd/wheels from %s: %.2f s old (%d so far)",
                                 msg.source, now - msg.stamp, self.stale_commands)
            return []
        limit = self.config.wheel_limit
        speeds = (max(-limit, min(limit, int(msg.left))), max(-limit, min(limit, int(msg.right))))
        self.clamped += speeds != (msg.left, msg.right)
        self._pending, self._cmd_at = speeds, now
        return []

    # --- tick ----------------------------------------------------------------

    def on_tick(self, now: float) -> list[Message]:
        if self.state in ("stopped", "failed"):
            return []
        if self.state == "new":
            self.connect()
        self._watchdog(now)
        if self.state != "up":
            self._recover(now)
            if self.state != "up":
                return []
        try:
            until = self._until(now)
            self._drive(now, until)
            if not self._poll_due(now):
                return []
            values = self.link.read_proximity(until=until)
            left, right = self.link.read_encoders(until=until)
        except Preempted:
            self._poll_at = None  # the pre-empted poll runs at the next tick
            return self._stop_now(now)
        except LinkError as exc:
            self._fall("lost" if isinstance(exc, PortLost) else "mute", exc, now)
            return []
        self.polls += 1
        self._rate.tick(now)
        self._log_rate(now)
        return [Proximity(stamp=now, values=tuple(int(v) for v in values)), Encoders(stamp=now, left=left, right=right)]

    def _poll_due(self, now: float) -> bool:
        """True (and the next poll scheduled) when a poll is due; polls keep their cadence, not the tick's."""
        if self._poll_at is not None and now < self._poll_at - 1e-9:
            return False
        due = self._poll_at if self._poll_at is not None else now
        self._poll_at = due + self.poll_period if now - due < self.poll_period else now + self.poll_period
        return True

    def _deadline(self, now: float) -> float | None:
        """[s from now] until the watchdog must stop wheels that may be moving; None when they are stopped."""
        if self._cmd_at is None or self._pending == (0, 0):
            return None
        return self._cmd_at + self.config.cmd_timeout - now

    def _until(self, now: float) -> float | None:
        """The watchdog deadline on the link's clock (transactions still running then are pre-empted)."""
        left = self._deadline(now)
        return None if left is None else self.link.clock() + left

    def _watchdog(self, now: float) -> None:
        """Stop once the last command is ``cmd_timeout`` old (every time it happens, not only the first)."""
        left = self._deadline(now)
        if left is not None and left <= 1e-6:  # [s] float rounding of stamps must not delay it by a tick
            self._expire()

    def _expire(self) -> None:
        log.warning("no cmd/wheels for %.1f s: stopping", self.config.cmd_timeout)
        self.watchdog_stops += 1
        self._pending = (0, 0)
        if self.state == "mute":
            self.link.send_blind_stop()  # it may hear us even if its replies do not reach us

    def _stop_now(self, now: float) -> list[Message]:
        """The watchdog pre-empted a transaction: D,0,0 at once."""
        self._expire()
        try:
            self._drive(now, None)
        except LinkError as exc:
            self._fall("lost" if isinstance(exc, PortLost) else "mute", exc, now)
        return []

    def _drive(self, now: float, until: float | None) -> None:
        target = self._pending
        if target != self._sent or now - self._sent_at >= self.config.refresh:
            self._sent = None  # unknown until the robot confirms
            self.link.set_speeds(*target, until=until if target != (0, 0) else None)
            self._sent, self._sent_at = target, now

    def _log_rate(self, now: float) -> None:
        if self._log_at is None:
            self._log_at = now + self.config.log_period
        elif now >= self._log_at:
            self._log_at = now + self.config.log_period
            log.info("poll rate %.1f Hz (target %.1f); %s", self._rate.hz, self.config.poll_hz, self.link.counters())

    # --- faults --------------------------------------------------------------

    def _fall(self, state: str, exc: Exception, now: float | None) -> None:
        """Enter ``lost`` or ``mute``; the next attempt is scheduled by ``_recover``."""
        self.state, self._sent = state, None
        self._rate.pause()
        if state == "mute":
            self.link.send_blind_stop()  # it may still hear us
        else:
            self.link.close(stop=False)
        self._down_since = now
        self._retry_at = None if now is None else now + self._backoff.next()
        what = "port lost" if state == "lost" else "robot not answering"
        when = "at the next tick" if now is None else f"in {self._retry_at - now:.1f} s"
        log.warning("%s, %s %s (%s)", what, "reopening" if state == "lost" else "retrying", when, exc)

    def _recover(self, now: float) -> None:
        if self._down_since is None:
            self._down_since = now
        if self._retry_at is None:
            self._retry_at = now
        limit = self.config.give_up_after
        if limit is not None and now - self._down_since >= limit:
            self._give_up(now - self._down_since)
        if now < self._retry_at:
            return
        try:
            if not self.link.is_open:
                self.link.open()
            self.firmware = self.link.handshake(retries=1, until=self._until(now))  # may print its banner first
        except Preempted:
            self._expire()
            return
        except LinkError as exc:
            if isinstance(exc, PortLost) or not self.link.is_open:
                self.link.close(stop=False)
                self.state = "lost"
            self._retry_at = now + self._backoff.next()
            log.info("still down (%s); next attempt in %.1f s", exc, self._retry_at - now)
            return
        log.warning("%s after %.1f s: firmware %s", "port back" if self.state == "lost" else "robot answering again",
                    now - self._down_since, self.firmware)
        self.state, self._down_since, self._retry_at = "up", None, None
        self._backoff.reset()

    def _give_up(self, down_for: float) -> None:
        """Last D,0,0 attempt, then raise: the service ends (the runner calls on_stop)."""
        try:
            if not self.link.is_open:
                self.link.open()
            self.link.stop_wheels()
        except LinkError:
            pass
        self.link.close(stop=False)
        self.state = "failed"
        log.error("link down for %.1f s: giving up", down_for)
        raise LinkError(f"Khepera link on {self.config.port!r} down for {down_for:.1f} s: giving up")

    def stats(self) -> dict[str, Any]:
        return {
            "poll_hz": round(self._rate.hz, 2), "poll_hz_target": self.config.poll_hz, "link": self.state,
            "firmware": self.firmware, "polls": self.polls, "cmd_rejected": self.rejected,
            "cmd_clamped": self.clamped, "watchdog_stops": self.watchdog_stops, "stale_commands": self.stale_commands,
            "wheels": list(self._sent) if self._sent else None, **self.link.counters(),
        }


def measure_poll_rate(core: DriverCore, seconds: float = 2.0, clock: Callable[[], float] = time.monotonic,
                      sleep: Callable[[float], None] = time.sleep) -> float:
    """Tick ``core`` at its period for ``seconds`` as the runner does; the achieved poll rate [Hz].

    A perf figure, not a test: at 38400 baud the N, H and D exchanges take about
    25 ms of line time (11 bits per character), so a real robot tops out near 40 Hz.
    """
    start = clock()
    polls = core.polls
    now = start
    while now - start < seconds:
        core.on_tick(now)
        sleep(max(0.0, core.tick_period - (clock() - now)))
        now = clock()
    return (core.polls - polls) / (now - start)
