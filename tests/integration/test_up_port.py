"""``khepera up`` keeps its router port across a quick restart, and says loudly when the port is really taken;
zenoh configuration errors are reported as configuration errors."""

from __future__ import annotations

import signal
import socket

import pytest

from khepera.services.node.runtime import Bus
from khepera.services.node.zconfig import ZenohOptions, free_port, port_is_free
from khepera.tools.cli.up import choose_port
from tests.integration.conftest import Proc, wait_until

pytestmark = pytest.mark.integration


def _plain_bind_fails(port: int) -> bool:
    """What the old check did: bind without SO_REUSEADDR (refused while TIME_WAIT sockets hold the port)."""
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        try:
            s.bind(("127.0.0.1", port))
        except OSError:
            return True
    return False


def _ps_lists(port: int, service: str) -> bool:
    code, out = Proc(["ps", "--connect", f"tcp/127.0.0.1:{port}", "--timeout", "0.5"]).wait(timeout=30)
    return code == 0 and service in out


def test_a_stack_restarted_within_a_second_keeps_its_port(capsys):
    port = free_port()
    first = Proc(["up", "odometry", "--router-port", str(port)])
    try:
        with Bus(ZenohOptions(connect=(f"tcp/127.0.0.1:{port}",))) as bus:  # a client still connected at the stop
            assert wait_until(lambda: bus.alive_services(timeout=0.5), 30.0)
            first.stop(signal.SIGINT)
    finally:
        first.stop()
    assert _plain_bind_fails(port)  # control: the stopped router's TIME_WAIT sockets are there
    assert port_is_free(port) and choose_port(port) == port  # ... and do not make up move away
    assert "is taken" not in capsys.readouterr().err
    second = Proc(["up", "odometry", "--router-port", str(port)])
    try:
        assert wait_until(lambda: _ps_lists(port, "odometry"), 30.0, 0.2), second.stop()
    finally:
        second.stop(signal.SIGINT)


def test_a_port_that_is_really_taken_is_said_loudly(capsys):
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as holder:
        holder.bind(("127.0.0.1", 0))
        holder.listen(1)
        taken = holder.getsockname()[1]
        assert not port_is_free(taken)
        other = choose_port(taken)
    assert other != taken and f"port {taken} is taken" in capsys.readouterr().err


@pytest.mark.parametrize("argv, needle", [
    (["--cfg", "nosuch/key:1"], "zenoh config key 'nosuch/key' = 1: unknown key"),
    (["--cfg", 'scouting/multicast/enabled:"yes"'], "expected a boolean"),
    (["--cfg", "mode:{a:1}"], "zenoh config key 'mode'"),
    (["--zenoh-config", "BROKEN"], "line 3, column 1"),
])
def test_zenoh_config_errors_name_the_key_or_the_line(tmp_path, argv, needle):
    broken = tmp_path / "broken.json5"
    broken.write_text('{\n  mode: "client",\n  listen: [,\n}\n')
    argv = [str(broken) if a == "BROKEN" else a for a in argv]
    code, out = Proc(["ps", "--timeout", "0.2", *argv]).wait(timeout=30)
    assert code == 2 and needle in out and "router running" not in out and ".rs:" not in out, out
