"""The Khepera I serial protocol as a pure codec: commands out, replies in, framing.

No I/O here (framing apart from transport, like pyserial's ``threaded.Packetizer``):
``encode_command`` builds a command line, ``LineBuffer`` cuts received bytes
into reply lines and ``parse_reply`` checks one reply against its command.

Line endings. Replies end in CR LF (every source agrees). Commands are sent
with a single LF (``EOL``): Player's Khepera driver (38400 baud), K-Team's own
kMatlab ``kcmd``, pykhepera and Pyro all send LF; RoadNarrows and KiKS send
CR. CR LF is *not* used: should the ROM shell end a line on either byte, CR LF
is a command followed by an empty line, whose extra reply (or ``Command not
found``) would shift every later reply by one. A single terminator gives one
reply per command whatever the ROM does; ``encode_command(..., eol=b"\\r")``
is there should a robot turn out to want CR.
"""

from __future__ import annotations

import re

from khepera.protocol.errors import KheperaError

EOL = b"\n"  # command terminator (see the module docstring)
REPLY_EOL = b"\r\n"  # every reply ends in CR LF
MAX_LINE = 128  # [bytes] longest reply accepted; the longest real one (n or o, 8 x 4 digits) is 42
MAX_ARG_LINE = 64  # [bytes] longest command line built

INT32 = (-(2**31), 2**31 - 1)
SPEED = (-127, 127)  # D / E, pulses per 10 ms
PWM = (-255, 255)
IR = (0, 1023)  # N, O and I, 10-bit ADC
POSITION = (-(2**23) + 2, 2**23 - 2)  # C target, pulses
PID = (0, 2**16 - 1)
INT16 = (-(2**15), 2**15 - 1)  # E (a measured speed may overshoot ±127) and K fields, loosely bounded

# Command letter -> the ranges of its arguments (one tuple per argument).
COMMAND_ARGS: dict[str, tuple[tuple[int, int], ...]] = {
    "A": (PID,) * 3,
    "B": (),
    "C": (POSITION,) * 2,
    "D": (SPEED,) * 2,
    "E": (),
    "F": (PID,) * 3,
    "G": (INT32,) * 2,
    "H": (),
    "I": ((0, 15),),
    "J": ((0, 127), (0, 255)) * 2,
    "K": (),
    "L": ((0, 1), (0, 2)),
    "N": (),
    "O": (),
    "P": (PWM,) * 2,
}

# Command letter -> the ranges of its reply's integer values; B replies with two strings.
REPLY_VALUES: dict[str, tuple[tuple[int, int], ...]] = {
    **{c: () for c in "ACDFGJLP"},
    "E": (INT16,) * 2,
    "H": (INT32,) * 2,
    "I": (IR,),
    "K": (INT16,) * 6,
    "N": (IR,) * 8,
    "O": (IR,) * 8,
}
STRING_REPLIES = {"B": 2}  # B -> b,<bios>,<protocol>, e.g. b,5.02,5.01

ERROR_MARKERS = (b"protocol error", b"command not found", b"unrecognized command")
_INT = re.compile(rb"^\s*[+-]?\d{1,11}\s*$")
_VERSION = re.compile(r"^[0-9A-Za-z._-]{1,16}$")


class WireError(KheperaError, ValueError):
    """A command that cannot be built, or a reply that does not answer its command."""

    def __init__(self, message: str, line: bytes = b""):
        self.line = line
        super().__init__(f"{message}: {line[:60]!r}" if line else message)


def encode_command(letter: str, *args: int, eol: bytes = EOL) -> bytes:
    """``encode_command("D", 5, -5) == b"D,5,-5\\n"``; arguments checked against ``COMMAND_ARGS``."""
    if not (isinstance(letter, str) and len(letter) == 1 and "A" <= letter <= "Z"):
        raise WireError(f"a command is one uppercase letter, got {letter!r}")
    for a in args:
        if not isinstance(a, int) or isinstance(a, bool):
            raise WireError(f"{letter} arguments must be ints, got {a!r}")
    ranges = COMMAND_ARGS.get(letter)
    if ranges is not None:
        if len(args) != len(ranges):
            raise WireError(f"{letter} takes {len(ranges)} arguments, got {len(args)}")
        for a, (lo, hi) in zip(args, ranges):
            if not lo <= a <= hi:
                raise WireError(f"{letter} argument {a} outside {lo}..{hi}")
    line = ",".join([letter, *map(str, args)]).encode("ascii") + eol
    if len(line) > MAX_ARG_LINE:
        raise WireError(f"command line of {len(line)} bytes is too long")
    return line


def is_error_reply(line: bytes) -> bool:
    """``z,Protocol error``, ``Command not found`` and simulators' variants."""
    low = line.strip().lower()
    return low.startswith(b"z,") or any(m in low for m in ERROR_MARKERS)


def parse_reply(letter: str, line: bytes) -> tuple[int | str, ...]:
    """The values of the reply ``line`` (CR LF optional) to command ``letter``; raises WireError."""
    body = line.rstrip(b"\r\n")
    if is_error_reply(body):
        raise WireError(f"error reply to {letter}", body)
    fields = body.split(b",")
    if fields[0] != letter.lower().encode("ascii"):
        raise WireError(f"expected a reply to {letter}", body)
    values = fields[1:]
    if letter in STRING_REPLIES:
        return _strings(letter, values, body)
    ranges = REPLY_VALUES.get(letter)
    if ranges is not None and len(values) != len(ranges):
        raise WireError(f"{letter} reply needs {len(ranges)} values, got {len(values)}", body)
    ints = tuple(_int(v, body) for v in values)
    for v, (lo, hi) in zip(ints, ranges or ()):
        if not lo <= v <= hi:
            raise WireError(f"{letter} reply value {v} outside {lo}..{hi}", body)
    return ints


def _int(field: bytes, body: bytes) -> int:
    if not _INT.match(field):
        raise WireError(f"not an integer: {field[:16]!r}", body)
    return int(field)


def _strings(letter: str, values: list[bytes], body: bytes) -> tuple[str, ...]:
    if len(values) != STRING_REPLIES[letter]:
        raise WireError(f"{letter} reply needs {STRING_REPLIES[letter]} values, got {len(values)}", body)
    try:
        out = tuple(v.decode("ascii").strip() for v in values)
    except UnicodeDecodeError:
        raise WireError(f"{letter} reply is not ASCII", body) from None
    if not all(_VERSION.match(v) for v in out):
        raise WireError(f"{letter} reply is not a version", body)
    return out


COUNTER_RATE = SPEED[1] * 100  # [pulses / s] the top speed (127 pulses per 10 ms): no wheel counts faster
COUNTER_SLACK = SPEED[1]  # [pulses] one 10 ms control period of slack
_WRAP, _HALF = 1 << 32, 1 << 31


class CounterCheck:
    """Plausibility of successive H (position counter) replies, the check the protocol allows.

    A reply can parse and still be corrupt (a digit changed on the line). Between two
    readings a wheel cannot count more than ``COUNTER_RATE`` x the time between them
    (+ ``COUNTER_SLACK``): a reading beyond that is implausible. The reference is the
    last plausible reading; a genuine jump (counters reset by a power cycle or a G
    command) is accepted when a second reading agrees with the first. A corruption that
    stays within the bound (1929 for 1922) cannot be told from motion.
    """

    def __init__(self) -> None:
        self._ref: tuple[int, int, float] | None = None  # (left, right, time the reading was asked)
        self._suspect: tuple[int, int, float] | None = None

    def reset(self) -> None:
        """Forget the reference (a new port, maybe a new robot)."""
        self._ref = self._suspect = None

    def plausible(self, left: int, right: int, asked: float, got: float) -> bool:
        """True (and the reading becomes the reference) unless it moved faster than the top speed."""
        reading = (left, right, asked)
        ok = self._ref is None or _within(self._ref, left, right, got)
        if not ok and self._suspect is not None and _within(self._suspect, left, right, got):
            ok = True  # two readings agree: the counters really jumped
        if ok:
            self._ref, self._suspect = reading, None
        else:
            self._suspect = reading
        return ok


def _within(ref: tuple[int, int, float], left: int, right: int, got: float) -> bool:
    bound = COUNTER_RATE * max(got - ref[2], 0.0) + COUNTER_SLACK
    return all(abs((new - old + _HALF) % _WRAP - _HALF) <= bound for new, old in ((left, ref[0]), (right, ref[1])))


class LineBuffer:
    """Accumulates received bytes and returns complete lines (LF-terminated, CR stripped).

    A line longer than ``max_line`` is garbage: it is dropped up to its next LF
    and counted in ``overflows``, so bytes without a newline never grow memory
    beyond ``max_line``.
    """

    def __init__(self, max_line: int = MAX_LINE):
        assert max_line > 0, "max_line must be positive"
        self.max_line = max_line
        self.overflows = 0
        self._buf = bytearray()
        self._skipping = False  # inside an over-long line: drop until LF

    def feed(self, data: bytes) -> list[bytes]:
        """Add ``data``; return the lines it completed, without their CR LF."""
        lines = []
        self._buf += data
        while True:
            nl = self._buf.find(b"\n")
            if nl < 0:
                break
            line = bytes(self._buf[:nl])
            del self._buf[: nl + 1]
            if self._skipping:
                self._skipping = False
            elif len(line) > self.max_line:
                self.overflows += 1
            else:
                lines.append(line.rstrip(b"\r"))
        if len(self._buf) > self.max_line:
            if not self._skipping:
                self.overflows += 1
            self._skipping = True
            self._buf.clear()
        return lines

    @property
    def pending(self) -> int:
        """Bytes of an incomplete line held (a cut reply, if the link is quiet)."""
        return len(self._buf) + (1 if self._skipping else 0)

    def clear(self) -> None:
        """Forget any partial line (on resynchronisation)."""
        self._buf.clear()
        self._skipping = False
