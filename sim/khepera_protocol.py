"""The Khepera I serial protocol over a World: one command line in, one reply out.

Framing: an uppercase letter, optional comma-separated decimal integers, ended by
CR, LF or CRLF (the terminator may be left off by the caller). Replies are the
lowercase letter, `,v1,...`, then CR LF. Error replies (exact strings, from KiKS
`kiks_ksend.m` and the kMatlab readme; the real ROM's exact text is unconfirmed):

- a line that is not a known command letter: `Command not found\\r\\n`
- a known command with the wrong number of arguments, non-integer arguments or
  out-of-range LED arguments: `z,Protocol error\\r\\n`

Commands: A (speed PID, stored), B (`b,5.02,5.01`, the K-Team FAQ's version
reply), C (position target), D (speeds, clamped to +-127 like the hardware, then
to the world's wheel limit), E, F (position PID, stored), G, H, J (position
profile: only the max speed is used, no acceleration ramp), K, L, N, O.
K reports `k,Tl,Ml,El,Tr,Mr,Er`: T=1 on target, M=1 speed mode (K-Team koala
doc), E = the speed error in speed mode (commanded minus measured from the
encoders over the last 10 ms, so a blocked wheel shows it) or the remaining
pulses in position mode.

Time: with a clock, each command first advances the world by the wall time since
the previous command, in whole 10 ms ticks, so a driver polling the port sees
the robot move. Without a clock, time only moves through `advance()`.
"""
from __future__ import annotations

import threading
import time
from typing import Callable

from khepera.services.robot import constants as K
from khepera.sim.world import World

NOT_FOUND = b"Command not found\r\n"
PROTOCOL_ERROR = b"z,Protocol error\r\n"
N_ARGS = {"A": 3, "B": 0, "C": 2, "D": 2, "E": 0, "F": 3, "G": 2, "H": 0, "J": 4,
          "K": 0, "L": 2, "N": 0, "O": 0}
COUNTER_MAX = 2**23 - 2  # [pulse] position target range (RoadNarrows, Koala doc)


class KheperaProtocol:
    """Command handler; thread-safe. `clock` None = no real-time advance."""

    def __init__(self, world: World, clock: Callable[[], float] | None = time.monotonic,
                 max_catch_up: float = 3600.0):
        self.world = world
        self.clock = clock
        self.max_catch_up = max_catch_up  # [s] longest idle gap simulated at once
        self.leds = [0, 0]
        self.speed_pid = (3800, 800, 100)  # kMatlab defaults
        self.position_pid = (3000, 20, 4000)
        self.profile = (20, 64, 20, 64)  # vL, aL, vR, aR (kMatlab defaults)
        self.target: tuple[int, int] | None = None  # position mode when set
        self._measured = (0, 0)  # [pulse/10 ms] over the last tick
        self.lock = threading.RLock()  # held while a command runs; share it to touch the world
        self._last = clock() if clock else 0.0
        self._pending = 0.0  # [s] not yet simulated

    # ---- time ------------------------------------------------------------
    def sync(self) -> None:
        """Advance the world to the clock."""
        if self.clock is None:
            return
        now = self.clock()
        self._pending += min(max(0.0, now - self._last), self.max_catch_up)
        self._last = now
        ticks = int(self._pending / self.world.dt)
        self._pending -= ticks * self.world.dt
        self.advance_ticks(ticks)

    def advance_ticks(self, ticks: int) -> None:
        """Simulate `ticks` 10 ms ticks under the current mode."""
        w = self.world
        if ticks <= 0:
            return
        if self.target is not None:
            for done in range(ticks):
                if tuple(w.encoders) == self.target:  # on target: idle the rest at once
                    w.set_speeds(0, 0)
                    w.advance((ticks - done) * w.dt)
                    self._measured = (0, 0)
                    break
                self._position_tick()
            return
        before = w.encoders
        last = min(ticks, 1)
        if ticks > last:
            w.advance((ticks - last) * w.dt)
            before = w.encoders
        w.advance(last * w.dt)
        after = w.encoders
        self._measured = (after[0] - before[0], after[1] - before[1])

    def _position_tick(self) -> None:
        w = self.world
        enc = w.encoders
        vmax = (self.profile[0], self.profile[2])
        speeds = [max(-v, min(v, t - e)) for t, e, v in zip(self.target, enc, vmax)]
        w.set_speeds(*speeds)
        w.advance(w.dt)
        after = w.encoders
        self._measured = (after[0] - enc[0], after[1] - enc[1])

    # ---- commands --------------------------------------------------------
    def handle(self, line: bytes) -> bytes:
        """One command line -> its reply (b"" for an empty line)."""
        text = line.decode("ascii", errors="replace").strip("\r\n")
        if not text.strip():
            return b""
        letter, rest = text[0], text[1:]
        if letter not in N_ARGS or (rest and not rest.startswith(",")):
            return NOT_FOUND
        try:
            args = [int(a) for a in rest.split(",")[1:]] if rest else []
        except ValueError:
            return PROTOCOL_ERROR
        if len(args) != N_ARGS[letter]:
            return PROTOCOL_ERROR
        with self.lock:
            self.sync()
            values = getattr(self, f"_cmd_{letter}")(*args)
        if values is None:
            return PROTOCOL_ERROR
        return ",".join([letter.lower(), *map(str, values)]).encode() + b"\r\n"

    def _cmd_A(self, kp, ki, kd):
        self.speed_pid = (kp, ki, kd)
        return ()

    def _cmd_B(self):
        return (K.BIOS_VERSION, K.PROTOCOL_VERSION)

    def _cmd_C(self, left, right):
        if max(abs(left), abs(right)) > COUNTER_MAX:
            return None
        self.target = (left, right)
        return ()

    def _cmd_D(self, left, right):
        self.target = None
        clamp = lambda v: max(-K.SPEED_MAX, min(K.SPEED_MAX, v))  # noqa: E731
        self.world.set_speeds(clamp(left), clamp(right))
        return ()

    def _cmd_E(self):
        return self.world.speeds

    def _cmd_F(self, kp, ki, kd):
        self.position_pid = (kp, ki, kd)
        return ()

    def _cmd_G(self, left, right):
        self.world.set_encoders(_int32(left), _int32(right))
        return ()

    def _cmd_H(self):
        return tuple(_int32(v) for v in self.world.encoders)

    def _cmd_J(self, vl, al, vr, ar):
        if min(vl, vr) < 0:
            return None
        self.profile = (vl, al, vr, ar)
        return ()

    def _cmd_K(self):
        if self.target is None:
            err = [c - m for c, m in zip(self.world.speeds, self._measured)]
            on = [int(e == 0) for e in err]
            mode = 1
        else:
            err = [t - e for t, e in zip(self.target, self.world.encoders)]
            on = [int(e == 0) for e in err]
            mode = 0
        return (on[0], mode, err[0], on[1], mode, err[1])

    def _cmd_L(self, n, action):
        if n not in (0, 1) or action not in (0, 1, 2):
            return None
        self.leds[n] = 1 - self.leds[n] if action == 2 else action
        return ()

    def _cmd_N(self):
        return tuple(int(v) for v in self.world.read_proximity())

    def _cmd_O(self):
        return tuple(int(v) for v in self.world.ambient())


def _int32(value: int) -> int:
    """The robot's position counters are signed 32-bit and wrap."""
    return (value + 2**31) % 2**32 - 2**31
