"""Wrong use of view, bridge and convert: a clear message and exit code 2 (usage) or 1 (runtime)."""

from __future__ import annotations

import socket

import pytest

from tests.integration.conftest import Proc
from tests.unit.mcap_synth import record, samples

pytestmark = pytest.mark.integration


@pytest.mark.parametrize("args, text", [
    (["view", "--http", "host:abc"], "not a number"), (["bridge", "--ws", "127.0.0.1:99999"], "0..65535"),
    (["up", "odometry", "--view", "--http", ":x"], "not a number"), (["view", "/no/such.mcap"], "does not exist"),
])
def test_usage_errors_exit_2(args, text):
    code, out = Proc(args).wait()
    assert code == 2 and text in out and "Traceback" not in out, out


def test_not_a_recording_and_a_busy_port_exit_1(tmp_path):
    junk = tmp_path / "junk.mcap"
    junk.write_text("hello")
    for args in (["view", str(junk)], ["convert", str(junk), str(tmp_path / "out.mcap")]):
        code, out = Proc(args).wait()
        assert code == 1 and "not an MCAP recording" in out, out
    with socket.socket() as busy:
        busy.bind(("127.0.0.1", 0))
        busy.listen()
        port = busy.getsockname()[1]
        run = str(tmp_path / "run.mcap")
        record(run, samples(20, 5))
        for args in (["view", run, "--http", f"127.0.0.1:{port}"], ["bridge", "--ws", f"127.0.0.1:{port}"]):
            code, out = Proc(args).wait()
            assert code == 1 and "cannot serve" in out and "in use" in out and "Traceback" not in out, out
