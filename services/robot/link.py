"""The Khepera serial link: blocking command / reply transactions with resynchronisation.

``KheperaLink`` owns the port (pyserial, 8 data bits, no parity, 2 stop bits,
opened by URL so ``socket://`` and ``loop://`` work as well as a tty or pty).
A bad, garbled, cut or late reply is counted, the input is flushed and the
command is retried; only ``retries`` failures in a row raise ``LinkError``.
A port that fails under us raises ``PortLost``; one that cannot be found at
open raises ``PortNotFound``. The service logic (watchdog, polling,
reconnecting) is ``DriverCore`` in ``driver_core.py``.
"""

from __future__ import annotations

import errno
import logging
import os
import re
import time
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import serial
from khepera.protocol.errors import ConfigError, KheperaError

from khepera.services.robot.wire import SPEED, CounterCheck, LineBuffer, WireError, encode_command, parse_reply

log = logging.getLogger("khepera.driver")

READ_SLICE = 0.02  # [s] longest single blocking read, so a reply deadline is kept to within it


@dataclass(frozen=True)
class DriverConfig:
    """Settings of ``khepera driver``."""

    port: str  # device path or pyserial URL (socket://host:port, loop://)
    baud: int = 38400  # [bit/s]
    poll_hz: float = 20.0  # [Hz] N and H polls per second
    cmd_timeout: float = 0.5  # [s] stop the wheels when no cmd/wheels came for this long
    wheel_limit: int = 10  # [pulses / 10 ms] |D| is clamped to this
    reply_timeout: float = 0.1  # [s] per reply
    retries: int = 3  # resends after a bad or missing reply
    reconnect_backoff: tuple[float, float] = (0.2, 5.0)  # [s] first and longest delay between reconnects
    give_up_after: float | None = None  # [s] of a lost link before stopping the service; None: never
    refresh: float = 1.0  # [s] D is resent at least this often, even unchanged
    log_period: float = 10.0  # [s] between "poll rate" log lines

    def __post_init__(self) -> None:
        """Refuse a setting that would make the driver unsafe or unable to run (ValueError, kept under -O)."""
        lo, hi = self.reconnect_backoff
        checks = (
            (bool(self.port), "port is required (a device path or a pyserial URL)"),
            (self.baud > 0, f"baud must be positive, got {self.baud}"),
            (self.poll_hz > 0, f"poll_hz must be positive, got {self.poll_hz}"),
            (self.cmd_timeout > 0, f"cmd_timeout must be positive, got {self.cmd_timeout}"),
            (0 <= self.wheel_limit <= SPEED[1], f"wheel_limit must be within 0..{SPEED[1]}, got {self.wheel_limit}"),
            (self.reply_timeout > 0, f"reply_timeout must be positive, got {self.reply_timeout}"),
            (self.retries >= 0, f"retries must be >= 0, got {self.retries}"),
            (0 < lo <= hi, f"reconnect_backoff must be (first, longest) with 0 < first <= longest, got {(lo, hi)}"),
            (self.give_up_after is None or self.give_up_after > 0, "give_up_after must be positive or None"),
            (self.refresh > 0, f"refresh must be positive, got {self.refresh}"),
        )
        for ok, why in checks:
            if not ok:
                raise ConfigError(f"DriverConfig: {why}")


class LinkError(KheperaError):
    """The robot did not answer a command validly, ``retries`` times in a row."""


class PortLost(LinkError):
    """The port failed (unplugged, pty closed, socket reset): it must be reopened."""


class PortNotFound(LinkError):
    """The port cannot be opened: missing, refused, an invalid URL, no permission.

    Fatal (exit code 2) only at the first open; while reconnecting it means "still down".
    """

    def __init__(self, port: str, reason: object):
        self.port = port
        super().__init__(f"cannot open serial port {port!r}: {reason} (check --port)")


class Preempted(Exception):
    """A transaction was abandoned at its ``until`` deadline (the watchdog must send D,0,0 now)."""


class _Implausible(WireError):
    """A reply that parses but cannot be true (counters faster than the top speed)."""


class _NoReply(Exception):
    """No complete reply before the deadline (``cut`` when part of a line came)."""

    def __init__(self, cut: bool):
        self.cut = cut
        super().__init__("cut reply" if cut else "no reply")


class PortBusy(PortNotFound):
    """Another process holds the port (its exclusive lock): two drivers must never fight over one robot."""


BUSY = "in use by another process (it holds the port's exclusive lock; is another driver running?)"


def open_serial(config: DriverConfig) -> serial.SerialBase:
    """The port as the Khepera wants it: 8 data bits, no parity, 2 stop bits, no flow control.

    Opened exclusively (pyserial's ``exclusive=True``: ``flock(LOCK_EX | LOCK_NB)`` on POSIX), so a
    second driver, or a driver reconnecting while another process took the port, cannot open it.
    """
    return serial.serial_for_url(
        config.port, baudrate=config.baud, bytesize=serial.EIGHTBITS, parity=serial.PARITY_NONE,
        stopbits=serial.STOPBITS_TWO, timeout=min(READ_SLICE, config.reply_timeout),
        xonxoff=False, rtscts=False, dsrdtr=False, exclusive=True,
    )


def _is_busy(exc: BaseException) -> bool:
    return "exclusively lock" in str(exc) or getattr(exc, "errno", None) in (errno.EAGAIN, errno.EWOULDBLOCK)


def _reason(exc: BaseException) -> str:
    """``No such file or directory`` rather than pyserial's doubled "could not open port ...: [Errno 2] ..."."""
    if _is_busy(exc):
        return BUSY
    code = getattr(exc, "errno", None)
    found = re.search(r"\[Errno (\d+)\]", str(exc))
    if code is None and found:
        code = int(found.group(1))
    return os.strerror(code) if isinstance(code, int) else str(exc)


COUNTERS = ("tx", "rx", "garbled", "implausible", "timeouts", "resyncs", "stale", "failures", "reconnects")


class KheperaLink:
    """Blocking transactions with a Khepera over a pyserial port."""

    def __init__(self, config: DriverConfig, opener: Callable[[DriverConfig], Any] = open_serial,
                 clock: Callable[[], float] = time.monotonic):
        self.config = config
        self._opener, self.clock = opener, clock
        self._ser: Any = None
        self._lines = LineBuffer()
        self._ready: deque[bytes] = deque()
        self._opened_before = False
        self.firmware: tuple[str, str] | None = None  # (bios, protocol) from B
        self.tx = self.rx = self.garbled = self.timeouts = 0  # commands sent, valid replies, bad ones, silences
        self.implausible = 0  # replies that parsed but cannot be true (CounterCheck)
        self._counters = CounterCheck()
        self.resyncs = self.stale = self.failures = self.reconnects = 0  # flush+retry, unsolicited input, LinkErrors

    def counters(self) -> dict[str, int]:
        return {name: getattr(self, name) for name in COUNTERS}

    @property
    def is_open(self) -> bool:
        return self._ser is not None

    def open(self) -> None:
        """Open the port (``PortNotFound`` if it cannot be) and drop any input waiting there."""
        self.close(stop=False)
        try:
            self._ser = self._opener(self.config)
        except (serial.SerialException, OSError, ValueError) as exc:
            raise (PortBusy if _is_busy(exc) else PortNotFound)(self.config.port, _reason(exc)) from None
        self.reconnects += self._opened_before
        self._opened_before = True
        self._counters.reset()
        try:
            self._flush()  # a reset banner or replies to a previous session
        except PortLost as exc:
            raise PortNotFound(self.config.port, exc) from None

    def close(self, stop: bool = True) -> None:
        """Close the port, first stopping the wheels (best effort) if ``stop``."""
        if self._ser is None:
            return
        if stop:
            self.stop_wheels()  # may find the port broken, and close it
        ser, self._ser = self._ser, None
        if ser is None:
            return
        try:
            ser.close()
        except (serial.SerialException, OSError):
            pass

    def __enter__(self) -> KheperaLink:
        self.open()
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def handshake(self, retries: int | None = None, until: float | None = None) -> str:
        """Ask the firmware version (B); returns e.g. ``"BIOS 5.02, protocol 5.01"``."""
        bios, proto = self.transact("B", retries=retries, until=until)
        self.firmware = (str(bios), str(proto))
        return f"BIOS {bios}, protocol {proto}"

    def set_speeds(self, left: int, right: int, until: float | None = None) -> None:
        """D: wheel speeds [pulses / 10 ms]; the caller clamps to its limit."""
        self.transact("D", left, right, until=until)

    def read_proximity(self, until: float | None = None) -> tuple[int, ...]:
        """N: the 8 IR proximity values, 0..1023."""
        return self.transact("N", until=until)  # type: ignore[return-value]

    def read_encoders(self, until: float | None = None) -> tuple[int, int]:
        """H: the two 32-bit position counters [pulses]; an implausible reply is retried like a garbled one."""
        left, right = self.transact("H", until=until, check=self._check_counters)
        return int(left), int(right)

    def _check_counters(self, values: tuple[int | str, ...], asked: float) -> None:
        left, right = values
        if not self._counters.plausible(int(left), int(right), asked, self.clock()):
            raise _Implausible(f"H reply {left},{right} moved faster than the top speed")

    def stop_wheels(self) -> bool:
        """D,0,0 with one retry; False (never an exception) if it could not be confirmed."""
        try:
            self.transact("D", 0, 0, retries=1)
            return True
        except LinkError as exc:
            log.warning("could not confirm D,0,0: %s", exc)
            return False

    def send_blind_stop(self) -> None:
        """Write D,0,0 without waiting for the reply (for a robot that no longer answers)."""
        if self._ser is not None:
            try:
                self._io(self._ser.write, encode_command("D", 0, 0))
                self.tx += 1
            except PortLost:
                pass

    def transact(self, letter: str, *args: int, retries: int | None = None, until: float | None = None,
                 check: Callable[[tuple[int | str, ...], float], None] | None = None) -> tuple[int | str, ...]:
        """Send one command and return its reply's values, resynchronising on faults.

        ``until`` (on ``clock``): raise ``Preempted`` rather than start a try or keep waiting after it.
        ``check(values, asked_at)`` may refuse a reply that parsed (raising ``_Implausible``).
        """
        cmd = encode_command(letter, *args)
        if self._ser is None:
            raise PortLost(f"{self.config.port!r} is not open")
        tries = 1 + (self.config.retries if retries is None else retries)
        problems = []
        for attempt in range(tries):
            self._check_until(until)
            if attempt:
                self.resyncs += 1
                self._flush()
            elif self._ready or self._lines.pending or self._io(lambda: self._ser.in_waiting):
                self.stale += 1  # unsolicited bytes or late replies: drop them before asking
                self._flush()
            try:
                return self._exchange(letter, cmd, until, check)
            except _Implausible as exc:
                self.implausible += 1
                problems.append(str(exc))
            except WireError as exc:
                self.garbled += 1
                problems.append(str(exc))
            except _NoReply as exc:
                self.garbled += exc.cut
                self.timeouts += not exc.cut
                problems.append(str(exc))
        self.failures += 1
        raise LinkError(f"{letter}: no valid reply in {tries} tries ({'; '.join(problems)})")

    def _exchange(self, letter: str, cmd: bytes, until: float | None,
                  check: Callable[[tuple[int | str, ...], float], None] | None) -> tuple[int | str, ...]:
        asked = self.clock()
        self._io(self._ser.write, cmd)
        self.tx += 1
        values = parse_reply(letter, self._read_line(until))
        if check is not None:
            check(values, asked)
        self.rx += 1
        return values

    def _check_until(self, until: float | None) -> None:
        if until is not None and self.clock() >= until:
            raise Preempted()

    def _read_line(self, until: float | None = None) -> bytes:
        deadline = self.clock() + self.config.reply_timeout
        while not self._ready:
            self._check_until(until)
            before = self._lines.overflows
            chunk = self._io(lambda: self._ser.read(max(1, self._ser.in_waiting)))
            self._ready.extend(self._lines.feed(chunk))
            if self._lines.overflows != before:
                raise WireError("over-long line")
            if not self._ready and self.clock() >= deadline:
                raise _NoReply(cut=self._lines.pending > 0)
        return self._ready.popleft()

    def _flush(self) -> None:
        self._lines.clear()
        self._ready.clear()
        if self._ser is not None:
            self._io(self._ser.reset_input_buffer)

    def _io(self, fn: Callable[..., Any], *args: Any) -> Any:
        """Call a port method; a port failure closes the port and raises ``PortLost``."""
        try:
            return fn(*args)
        except (serial.SerialException, OSError) as exc:
            ser, self._ser = self._ser, None
            try:
                ser.close()
            except Exception:  # the port is already broken; closing is a courtesy
                pass
            raise PortLost(f"port {self.config.port!r} lost: {exc}") from None
