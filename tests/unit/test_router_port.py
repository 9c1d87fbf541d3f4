"""The router reports the port it bound for a port 0 (``khepera router --port-file``)."""

from __future__ import annotations

import socket

from khepera.tools.cli.router_cmd import bound_endpoints, listening_ports


def test_a_port_0_gets_the_listening_port_no_other_endpoint_names():
    assert bound_endpoints(["tcp/127.0.0.1:0"], [41000]) == ["tcp/127.0.0.1:41000"]
    assert bound_endpoints(["tcp/127.0.0.1:7447", "tls/127.0.0.1:0"], [7447, 41001]) == \
        ["tcp/127.0.0.1:7447", "tls/127.0.0.1:41001"]
    assert bound_endpoints(["tcp/127.0.0.1:7447"], []) == ["tcp/127.0.0.1:7447"]
    assert bound_endpoints(["tcp/127.0.0.1:0"], []) == ["tcp/127.0.0.1:0"], "nothing found: left as it was"


def test_the_listening_ports_of_this_process_are_found():
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
        assert port not in listening_ports(), "bound but not listening"
        s.listen()
        assert port in listening_ports()
