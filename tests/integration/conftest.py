"""Real processes on loopback: a router on a random free port, services as subprocesses."""

from __future__ import annotations

import itertools
import os
import re
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import pytest

from khepera.services.node.zconfig import ZenohOptions
from tests.integration.netns import LoggedProc, khepera

pytestmark = pytest.mark.integration
UP_LINE = re.compile(r"khepera up: .* on (tcp/127\.0\.0\.1:(\d+))")
_routers = itertools.count()


class Proc:
    """A khepera subprocess whose output is kept for assertions."""

    def __init__(self, args: list[str], env: dict | None = None, log=None):
        self.args = args
        self.log = log
        self.proc = subprocess.Popen([sys.executable, "-m", "khepera.tools.cli.cli", *args], stdout=subprocess.PIPE,
                                     stderr=subprocess.STDOUT, text=True, env={**os.environ, "PYTHONUNBUFFERED": "1",
                                                                               **(env or {})},
                                     start_new_session=True)

    def stop(self, sig=signal.SIGTERM, timeout=30.0) -> str:  # a launcher gives each service STOP_GRACE
        if self.proc.poll() is None:
            self.proc.send_signal(sig)
        try:
            out, _ = self.proc.communicate(timeout=timeout)
        except subprocess.TimeoutExpired:
            self.proc.kill()
            out, _ = self.proc.communicate()
        return out or ""

    def wait(self, timeout=30.0) -> tuple[int, str]:
        try:
            out, _ = self.proc.communicate(timeout=timeout)
        except subprocess.TimeoutExpired:
            self.proc.kill()
            out, _ = self.proc.communicate()
            raise AssertionError(f"{self.args} did not finish in {timeout} s:\n{out}")
        return self.proc.returncode, out


def start_router(*args: str, scheme: str = "tcp", timeout: float = 30.0) -> tuple[Proc, str]:
    """``khepera router`` on a loopback port it binds itself (port 0, read back from --port-file): no window
    in which another process can take a port picked for it. (process, endpoint)."""
    port_file = Path(tempfile.gettempdir()) / f"khepera-test-router-{os.getpid()}-{next(_routers)}.port"
    port_file.unlink(missing_ok=True)
    proc = Proc(["router", "--listen", f"{scheme}/127.0.0.1:0", "--port-file", str(port_file), *args])
    ok = wait_until(lambda: port_file.exists() or proc.proc.poll() is not None, timeout, 0.05)
    if not (ok and port_file.exists()):
        raise AssertionError(f"the router did not report its port:\n{proc.stop()}")
    endpoint = port_file.read_text().split()[0]
    port_file.unlink()
    return proc, endpoint


def start_up(*args: str, env: dict | None = None, timeout: float = 60.0) -> tuple[LoggedProc, str]:
    """``khepera up --router-port 0 ARGS``: the embedded router binds a port itself; (process, endpoint)."""
    up = LoggedProc(khepera("up", "--router-port", "0", *args), env)
    if up.wait_for(UP_LINE.pattern, timeout) is None:
        raise AssertionError(f"khepera up did not start its router:\n{up.stop()[-3000:]}")
    return up, next(m.group(1) for _, line in up.lines if (m := UP_LINE.search(line)))


@pytest.fixture
def router():
    """A router process on a loopback port of its own; yields its endpoint."""
    proc, endpoint = start_router()
    yield endpoint
    proc.stop()


@pytest.fixture
def zopts(router) -> ZenohOptions:
    return ZenohOptions(connect=(router,))


@pytest.fixture
def spawn(router):
    """Start ``khepera <args>`` connected to the test router; all are stopped at the end."""
    procs: list[Proc] = []

    def start(*args: str, zenoh: bool = True, env: dict | None = None) -> Proc:
        args = list(args)
        if zenoh:
            args = [args[0], "--connect", router, *args[1:]]
        p = Proc(args, env=env)
        procs.append(p)
        return p

    yield start
    for p in procs:
        p.stop(timeout=5.0)


def wait_for_subscriber(bus, key: str, timeout: float = 15.0) -> bool:
    """Until ``bus``'s session knows a subscriber of ``key`` (zenoh's matching status): a process's readiness."""
    publisher = bus.session.declare_publisher(key)
    try:
        return bool(wait_until(lambda: publisher.matching_status.matching, timeout, 0.02))
    finally:
        publisher.undeclare()


def wait_until(predicate, timeout: float = 10.0, interval: float = 0.05):
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        value = predicate()
        if value:
            return value
        time.sleep(interval)
    return predicate()
