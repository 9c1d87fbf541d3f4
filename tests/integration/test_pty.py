"""The simulated Khepera on a real pseudo-terminal and on TCP, through pyserial."""
import os
import time

import pytest
import serial

from khepera.sim.arena import load_arena
from khepera.sim.pty_server import Faults, PtyServer, SocketServer
from khepera.sim.world import World
from tests.integration.conftest import wait_until


def open_port(path):
    return serial.Serial(path, 38400, bytesize=8, parity="N", stopbits=2, timeout=1.0)


def ask(port, cmd: bytes) -> bytes:
    port.write(cmd)
    return port.read_until(b"\r\n")


@pytest.fixture
def server(tmp_path):
    srv = PtyServer(World(load_arena("open"), seed=1), link=tmp_path / "khepera")
    srv.start()
    yield srv
    srv.stop()


def test_commands_over_the_pty(server):
    with open_port(str(server.link)) as port:
        assert ask(port, b"B\r") == b"b,5.02,5.01\r\n"
        assert ask(port, b"D,5,5\n") == b"d\r\n"
        assert ask(port, b"E\n") == b"e,5,5\r\n"
        first = int(ask(port, b"H\n").split(b",")[1])
        # it moves in real time: a later poll reads a larger left count
        assert wait_until(lambda: int(ask(port, b"H\n").split(b",")[1]) > first, 10.0)
        reply = ask(port, b"N\n")
        assert reply.startswith(b"n,") and len(reply.split(b",")) == 9
        assert ask(port, b"Q\n") == b"Command not found\r\n"
        assert ask(port, b"D,1\n") == b"z,Protocol error\r\n"


def test_garbage_and_long_lines_then_a_valid_command(server):
    with open_port(server.path) as port:
        port.write(bytes(range(256)) * 4 + b"\n")
        port.write(b"B\n")  # a marker: every reply to the garbage comes before its reply
        deadline = time.monotonic() + 10.0
        while port.read_until(b"\r\n") != b"b,5.02,5.01\r\n" and time.monotonic() < deadline:
            pass
        assert ask(port, b"B\n") == b"b,5.02,5.01\r\n"


def test_client_closes_and_reopens(server):
    with open_port(server.path) as port:
        assert ask(port, b"G,7,7\n") == b"g\r\n"
    with open_port(server.path) as port:
        assert ask(port, b"H\n") == b"h,7,7\r\n"


def test_vanish_and_reappear(server):
    link = server.link
    with open_port(str(link)) as port:
        assert ask(port, b"B\n").startswith(b"b,")
        server.vanish()
        assert not os.path.lexists(link)
        with pytest.raises(serial.SerialException):
            port.write(b"B\n")
            port.read_until(b"\r\n")
            port.write(b"B\n")
            port.read_until(b"\r\n")
    server.reappear()
    with open_port(str(link)) as port:
        assert ask(port, b"B\n") == b"b,5.02,5.01\r\n"


def test_faults_drop_garble_truncate(server):
    with open_port(server.path) as port:
        server.faults.drop = 1.0
        port.timeout = 0.3
        assert ask(port, b"B\n") == b""
        server.faults.drop = 0.0
        server.faults.truncate = 1.0
        reply = ask(port, b"B\n")
        assert not reply.endswith(b"\r\n") and b"b,5.02,5.01\r\n".startswith(reply)
        server.faults.truncate = 0.0
        server.faults.garble = 1.0
        clean = b"b,5.02,5.01\r\n"
        port.write(b"B\n")
        # a garbled reply has the clean reply's length: wait for all of it, then it must differ
        assert wait_until(lambda: port.in_waiting >= len(clean), 10.0), "no garbled reply came"
        assert port.read(len(clean)) != clean
        server.faults.garble = 0.0
        port.reset_input_buffer()
        assert ask(port, b"B\n") == b"b,5.02,5.01\r\n"


def test_socket_server():
    with SocketServer(World(load_arena("open"), seed=1), faults=Faults()) as srv:
        with serial.serial_for_url(srv.url, timeout=1.0) as port:
            assert ask(port, b"B\n") == b"b,5.02,5.01\r\n"
            assert ask(port, b"D,3,-3\n") == b"d\r\n"
            assert ask(port, b"E\n") == b"e,3,-3\r\n"
        with serial.serial_for_url(srv.url, timeout=1.0) as port:
            assert ask(port, b"E\n") == b"e,3,-3\r\n"
