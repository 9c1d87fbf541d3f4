"""Start services as their own OS processes, forward their logs, stop them together.

Each service is a fresh ``python -m khepera.tools.cli.cli <command> ...`` process
(subprocess: fork + exec, never a fork that keeps a zenoh session). The
launcher itself opens no zenoh session.
"""

from __future__ import annotations

import os
import shlex
import signal
import subprocess
import sys
import threading
import time
from dataclasses import dataclass, field
from typing import IO

from khepera.services.node.zconfig import BLOCK_WAIT_BEFORE_CLOSE, ZenohOptions

COLOURS = ("36", "33", "35", "32", "34", "31", "96", "93", "95", "92")
# [s] between SIGTERM and SIGKILL: longer than a publish can block on a congested link (a service caught in one when
# its stop comes still stops cleanly after it; the driver then still sends its D,0,0)
STOP_GRACE = BLOCK_WAIT_BEFORE_CLOSE + 3.0
RESTART_BACKOFF = (0.5, 5.0)  # [s] first and longest wait before a restart


def _die_with_parent() -> None:
    """In the child, before exec: SIGTERM when the launcher dies, even by SIGKILL (Linux prctl)."""
    try:
        import ctypes

        ctypes.CDLL("libc.so.6", use_errno=True).prctl(1, signal.SIGTERM)  # PR_SET_PDEATHSIG
    except (OSError, AttributeError):  # not Linux: children outlive a killed launcher
        pass


@dataclass
class ServiceSpec:
    """One service: a khepera subcommand and its arguments."""

    name: str
    command: str
    args: list[str] = field(default_factory=list)
    zenoh: bool = True  # whether the command takes the zenoh options

    @classmethod
    def parse(cls, text: str) -> ServiceSpec:
        words = shlex.split(text)
        if not words:
            raise ValueError("empty service spec")
        name = words[0]
        for i, w in enumerate(words[1:], 1):  # an explicit name: "--name NAME"
            if w == "--as" and i + 1 < len(words):
                name = words[i + 1]
                words = words[:i] + words[i + 2:]
                break
        return cls(name=name, command=words[0], args=words[1:], zenoh=words[0] != "router")


@dataclass
class Child:
    spec: ServiceSpec
    proc: subprocess.Popen
    colour: str
    restarts: int = 0
    started: float = field(default_factory=time.monotonic)


class Launcher:
    """Runs the specs; ``run(stop)`` returns the exit code."""

    def __init__(self, specs: list[ServiceSpec], zopts: ZenohOptions, *, restart: bool = False,
                 log_level: str = "info", out: IO[str] | None = None, env: dict[str, str] | None = None):
        names = [s.name for s in specs]
        dupes = {n for n in names if names.count(n) > 1}
        if dupes:
            raise ValueError(f"services need distinct names ({', '.join(sorted(dupes))} twice): add '--as NAME'")
        self.specs, self.zopts, self.restart = specs, zopts, restart
        self.log_level, self.out = log_level, out or sys.stderr
        self.env = {**os.environ, "PYTHONUNBUFFERED": "1", **(env or {})}
        self.children: dict[str, Child] = {}
        self._out_lock = threading.Lock()
        self.width = max([len(n) for n in names] + [6])
        self.failed: str | None = None

    def argv(self, spec: ServiceSpec) -> list[str]:
        argv = [sys.executable, "-m", "khepera.tools.cli.cli", "--log-level", self.log_level, spec.command]
        if spec.zenoh:
            argv += self.zopts.as_args()
        return argv + spec.args

    def say(self, name: str, colour: str, line: str) -> None:
        tty = getattr(self.out, "isatty", lambda: False)()
        tag = f"[{name:<{self.width}}]"
        with self._out_lock:
            self.out.write((f"\x1b[{colour}m{tag}\x1b[0m " if tty else tag + " ") + line.rstrip("\n") + "\n")
            self.out.flush()

    def _forward(self, child: Child) -> None:
        assert child.proc.stdout is not None
        for line in child.proc.stdout:
            self.say(child.spec.name, child.colour, line)

    def spawn(self, spec: ServiceSpec, restarts: int = 0) -> Child:
        colour = COLOURS[self.specs.index(spec) % len(COLOURS)]
        proc = subprocess.Popen(self.argv(spec), stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
                                env=self.env, stdin=subprocess.DEVNULL, start_new_session=True,
                                preexec_fn=_die_with_parent)
        child = Child(spec, proc, colour, restarts)
        self.children[spec.name] = child
        threading.Thread(target=self._forward, args=(child,), daemon=True).start()
        return child

    def start(self, specs: list[ServiceSpec] | None = None) -> None:
        """Spawn the specs (default: all) that are not running yet."""
        for spec in specs or self.specs:
            if spec.name not in self.children:
                self.spawn(spec)

    def check(self) -> str | None:
        """Restart or report dead children; returns the name of one that ends the run."""
        for name, child in list(self.children.items()):
            code = child.proc.poll()
            if code is None:
                continue
            if not self.restart:
                self.say(name, child.colour, f"exited with code {code}: stopping everything")
                return name
            wait = min(RESTART_BACKOFF[0] * 2 ** child.restarts, RESTART_BACKOFF[1])
            if time.monotonic() - child.started > 30.0:
                wait = RESTART_BACKOFF[0]  # it ran a while: not a crash loop
            self.say(name, child.colour, f"exited with code {code}: restarting in {wait:.1f} s")
            time.sleep(wait)
            self.spawn(child.spec, child.restarts + 1)
        return None

    def stop(self) -> None:
        """Stop the children in reverse start order (the driver before the robot it talks to, the router
        last, so every service can still send its final messages): SIGTERM, then SIGKILL after the grace."""
        for child in reversed(list(self.children.values())):
            if child.proc.poll() is None:
                child.proc.send_signal(signal.SIGTERM)
            try:
                child.proc.wait(timeout=STOP_GRACE)
            except subprocess.TimeoutExpired:
                self.say(child.spec.name, child.colour, "did not stop in time: killed")
                child.proc.kill()
                child.proc.wait()

    def run(self, stop: threading.Event) -> int:
        """Until ``stop`` or a child dies (without --restart). Returns the exit code."""
        self.start()
        try:
            while not stop.wait(0.2):
                self.failed = self.check()
                if self.failed:
                    break
        finally:
            self.stop()
        return 1 if self.failed else 0
