"""Hosts as network namespaces for multi-host tests, and processes whose log is read as it comes.

``Network(["a", "b", "c"])`` creates one namespace per host plus one holding a
bridge; each host gets ``eth0`` (a veth whose other end is a bridge port) with
the address ``10.77.0.<i+1>/24`` and its loopback up. The addresses exist only
inside these namespaces. Names carry ``khtest<pid>x<n>``, so parallel runs do
not collide and ``clean_leftovers`` removes what a crashed run left behind.
``teardown`` (also on failure: use it from a fixture's ``finally``) stops every
process started with ``run_in`` and deletes the namespaces.
"""

from __future__ import annotations

import itertools
import os
import re
import signal
import subprocess
import sys
import threading
import time

from khepera.tools.fleet.netns import ip as _ip
from khepera.tools.fleet.netns import unavailable_reason as _unavailable

PREFIX = "khtest"
SUBNET = "10.77.0"  # /24, inside the namespaces only
_count = itertools.count()


class LoggedProc:
    """A subprocess whose merged stdout / stderr is read line by line, each line with its arrival time."""

    def __init__(self, argv: list[str], env: dict | None = None):
        self.argv = argv
        self.proc = subprocess.Popen(argv, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
                                     stdin=subprocess.DEVNULL, start_new_session=True,
                                     env={**os.environ, "PYTHONUNBUFFERED": "1", **(env or {})})
        self.lines: list[tuple[float, str]] = []  # (time.monotonic(), line)
        self._reader = threading.Thread(target=self._read, daemon=True)
        self._reader.start()

    def _read(self) -> None:
        assert self.proc.stdout is not None
        for line in self.proc.stdout:
            self.lines.append((time.monotonic(), line.rstrip("\n")))

    @property
    def pid(self) -> int:
        return self.proc.pid

    def text(self) -> str:
        return "\n".join(line for _, line in list(self.lines))

    def find(self, pattern: str, since: float = 0.0) -> float | None:
        """Arrival time of the first line after ``since`` matching the regular expression."""
        rx = re.compile(pattern)
        return next((t for t, line in list(self.lines) if t >= since and rx.search(line)), None)

    def wait_for(self, pattern: str, timeout: float, since: float = 0.0) -> float | None:
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            t = self.find(pattern, since)
            if t is not None or self.proc.poll() is not None:
                return t
            time.sleep(0.05)
        return self.find(pattern, since)

    def stop(self, sig: int = signal.SIGTERM, timeout: float = 10.0) -> str:
        """Signal the process group, SIGKILL it after ``timeout``; the whole log."""
        for s, wait in ((sig, timeout), (signal.SIGKILL, 5.0)):
            if self.proc.poll() is not None:
                break
            try:
                os.killpg(self.proc.pid, s)
            except ProcessLookupError:
                break
            try:
                self.proc.wait(timeout=wait)
            except subprocess.TimeoutExpired:
                continue
        self._reader.join(timeout=2.0)
        return self.text()

    def wait(self, timeout: float = 30.0) -> tuple[int, str]:
        """(exit code, whole log) once the process ends by itself; AssertionError after ``timeout``."""
        try:
            code = self.proc.wait(timeout=timeout)
        except subprocess.TimeoutExpired:
            raise AssertionError(f"{self.argv} did not finish in {timeout} s:\n{self.stop()[-3000:]}") from None
        self._reader.join(timeout=2.0)
        return code, self.text()


def khepera(*args: str) -> list[str]:
    """argv of a khepera command run by this interpreter."""
    return [sys.executable, "-m", "khepera.tools.cli.cli", *args]


def namespaces() -> list[str]:
    out = _ip("netns", "list", check=False)
    return [line.split()[0] for line in out.stdout.splitlines() if line.strip()]


def clean_leftovers(prefix: str = PREFIX) -> list[str]:
    """Delete namespaces of our prefix whose creating process is gone (a crashed earlier run)."""
    removed = []
    for name in namespaces():
        m = re.match(rf"{prefix}(\d+)x", name)
        if m and not os.path.exists(f"/proc/{m.group(1)}"):
            _ip("netns", "delete", name, check=False)
            removed.append(name)
    return removed


def unavailable_reason() -> str | None:
    """Why namespaces cannot be made here (not root, no ``ip``), or None."""
    return _unavailable(PREFIX)


class Network:
    """Hosts as namespaces on one bridge (in a namespace of its own)."""

    def __init__(self, hosts: list[str], subnet: str = SUBNET):
        self.tag = f"{PREFIX}{os.getpid()}x{next(_count)}"
        self.hosts = list(hosts)
        self.subnet = subnet
        self.bridge = f"{self.tag}-br"
        self.procs: list[LoggedProc] = []
        self.created: list[str] = []
        try:
            self._build()
        except Exception:
            self.teardown()
            raise

    def ns(self, host: str) -> str:
        return f"{self.tag}-{host}"

    def address(self, host: str) -> str:
        return f"{self.subnet}.{self.hosts.index(host) + 1}"

    def _add(self, name: str) -> None:
        _ip("netns", "add", name)
        self.created.append(name)
        _ip("link", "set", "lo", "up", ns=name)

    def _build(self) -> None:
        self._add(self.bridge)
        _ip("link", "add", "br0", "type", "bridge", ns=self.bridge)
        _ip("link", "set", "br0", "up", ns=self.bridge)
        for host in self.hosts:
            ns, port = self.ns(host), self._port(host)
            self._add(ns)
            # created inside the bridge namespace, the peer moved straight into the host: no name in the root one
            _ip("link", "add", port, "type", "veth", "peer", "name", "eth0", "netns", ns, ns=self.bridge)
            _ip("link", "set", port, "master", "br0", ns=self.bridge)
            _ip("link", "set", port, "up", ns=self.bridge)
            _ip("addr", "add", f"{self.address(host)}/24", "dev", "eth0", ns=ns)
            _ip("link", "set", "eth0", "up", ns=ns)

    def _port(self, host: str) -> str:
        return f"p-{host}"[:15]

    def run_in(self, host: str, argv: list[str], env: dict | None = None) -> LoggedProc:
        """Start ``argv`` inside the host's namespace; stopped by ``teardown``."""
        proc = LoggedProc(["ip", "netns", "exec", self.ns(host), *argv], env=env)
        self.procs.append(proc)
        return proc

    def link(self, host: str, up: bool) -> None:
        """Take the host's cable out of the bridge (down) or put it back (up)."""
        _ip("link", "set", self._port(host), "up" if up else "down", ns=self.bridge)

    def reachable(self, src: str, dst: str, timeout: float = 1.0) -> bool:
        """Whether ``dst`` answers a TCP connect from ``src`` (a refused connect counts: the host is there)."""
        code = ("import socket,sys\ntry: socket.create_connection((sys.argv[1], 9), timeout=float(sys.argv[2]))\n"
                "except ConnectionRefusedError: pass\nexcept OSError: sys.exit(1)")
        out = subprocess.run(["ip", "netns", "exec", self.ns(src), sys.executable, "-c", code, self.address(dst),
                              str(timeout)], capture_output=True, text=True, timeout=timeout + 10)
        return out.returncode == 0

    def teardown(self) -> None:
        for proc in reversed(self.procs):
            try:
                proc.stop(timeout=5.0)
            except Exception:  # keep tearing down
                pass
        self.procs.clear()
        for name in reversed(self.created):
            _ip("netns", "delete", name, check=False)
        self.created.clear()

    def __enter__(self) -> Network:
        return self

    def __exit__(self, *exc: object) -> None:
        self.teardown()
