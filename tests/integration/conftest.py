"""Real processes on loopback: a router on a random free port, services as subprocesses."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time

import pytest

from khepera.services.zconfig import ZenohOptions, free_port
from khepera.tools.up import wait_for_port

pytestmark = pytest.mark.integration


class Proc:
    """A khepera subprocess whose output is kept for assertions."""

    def __init__(self, args: list[str], env: dict | None = None, log=None):
        self.args = args
        self.log = log
        self.proc = subprocess.Popen([sys.executable, "-m", "khepera.tools.cli", *args], stdout=subprocess.PIPE,
                                     stderr=subprocess.STDOUT, text=True, env={**os.environ, "PYTHONUNBUFFERED": "1",
                                                                               **(env or {})},
                                     start_new_session=True)

    def stop(self, sig=signal.SIGTERM, timeout=10.0) -> str:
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


@pytest.fixture
def router():
    """A router process on a free loopback port; yields its endpoint."""
    port = free_port()
    endpoint = f"tcp/127.0.0.1:{port}"
    proc = Proc(["router", "--listen", endpoint])
    assert wait_for_port("127.0.0.1", port, 15.0), proc.stop()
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


def wait_until(predicate, timeout: float = 10.0, interval: float = 0.05):
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        value = predicate()
        if value:
            return value
        time.sleep(interval)
    return predicate()
