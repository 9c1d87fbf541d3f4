"""Run ``khepera router`` with no flags, then a default client and a default peer session; again with a
config file (argv[1]) that sets neither listen nor scouting. Print their sockets as JSON
({who: [{proto, addr, port, listening, loopback}]}). Used by test_access_control.py, inside a private
network namespace when it can be."""

from __future__ import annotations

import ipaddress
import json
import os
import socket
import subprocess
import sys
import time

TCP_LISTEN, UDP_UNCONNECTED = "0A", "07"
BARE = sys.argv[1] if len(sys.argv) > 1 else ""  # a config file that sets neither listen nor scouting


def _addr(hexaddr: str) -> tuple[str, int]:
    ip, port = hexaddr.split(":")
    raw = bytes.fromhex(ip)
    if len(raw) == 4:
        return socket.inet_ntop(socket.AF_INET, raw[::-1]), int(port, 16)
    words = b"".join(raw[i:i + 4][::-1] for i in range(0, 16, 4))  # four host-order 32-bit words
    return socket.inet_ntop(socket.AF_INET6, words), int(port, 16)


def _loopback(addr: str) -> bool:
    ip = ipaddress.ip_address(addr)
    mapped = getattr(ip, "ipv4_mapped", None)
    return (mapped or ip).is_loopback


def sockets_of(pid: int) -> list[dict]:
    """The TCP and UDP sockets a process holds, from /proc (no psutil)."""
    inodes = set()
    for fd in os.listdir(f"/proc/{pid}/fd"):
        try:
            link = os.readlink(f"/proc/{pid}/fd/{fd}")
        except OSError:
            continue
        if link.startswith("socket:["):
            inodes.add(link[8:-1])
    out = []
    for proto in ("tcp", "tcp6", "udp", "udp6"):
        with open(f"/proc/{pid}/net/{proto}") as f:
            next(f)
            for line in f:
                cols = line.split()
                if cols[9] in inodes:
                    addr, port = _addr(cols[1])
                    listening = cols[3] == (TCP_LISTEN if proto.startswith("tcp") else UDP_UNCONNECTED)
                    out.append({"proto": proto, "addr": addr, "port": port, "listening": listening,
                                "loopback": _loopback(addr)})
    return out


def main() -> None:
    import zenoh

    from khepera.services.node.zconfig import DEFAULT_PORT, ZenohOptions, build_config
    from khepera.tools.cli.up import wait_for_port

    found = {}
    for label, extra in (("", []), (" with a config file", ["--zenoh-config", BARE])):
        router = subprocess.Popen([sys.executable, "-m", "khepera.tools.cli.cli", "router", *extra],
                                  stdout=subprocess.DEVNULL)
        try:
            if not wait_for_port("127.0.0.1", DEFAULT_PORT, 15.0):
                raise SystemExit(f"the default router{label} did not come up on 127.0.0.1:{DEFAULT_PORT}")
            for mode in ("client", "peer"):
                session = zenoh.open(build_config(ZenohOptions(mode=mode, config_file=extra[-1] if extra else None)))
                time.sleep(0.5)
                found[mode + label] = sockets_of(os.getpid())
                session.close()
            found["router" + label] = sockets_of(router.pid)
        finally:
            router.terminate()
            router.wait(10)
    print(json.dumps(found))


if __name__ == "__main__":
    main()
