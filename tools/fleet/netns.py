"""Two "hosts" as network namespaces joined by one veth cable, for ``khepera perf --only fleet``.

``HostPair()`` creates ``<tag>-a`` (address 10.78.0.1) and ``<tag>-b``
(10.78.0.2), each with its loopback up; the addresses exist only inside them.
``prefix(host)`` is the argv prefix that runs a command on a host; ``close``
deletes both namespaces (deleting a namespace removes its end of the cable).
Names carry ``khperf<pid>``, so a leftover of a crashed run is recognisable.
``ip`` and ``unavailable_reason`` serve the multi-host tests too.
"""

from __future__ import annotations

import os
import subprocess
import sys

SUBNET = "10.78.0"
HOSTS = ("a", "b")


def ip(*args: str, ns: str | None = None, check: bool = True) -> subprocess.CompletedProcess:
    argv = ["ip", *(["netns", "exec", ns, "ip"] if ns else []), *args]
    out = subprocess.run(argv, capture_output=True, text=True, timeout=20)
    if check and out.returncode:
        raise RuntimeError(f"{' '.join(argv)} failed: {out.stderr.strip()}")
    return out


def unavailable_reason(prefix: str = "khperf") -> str | None:
    """Why namespaces cannot be made here (not root, no ``ip``), or None; the probe is ``<prefix><pid>xprobe``."""
    probe = f"{prefix}{os.getpid()}xprobe"
    try:
        out = ip("netns", "add", probe, check=False)
    except FileNotFoundError:
        return "the `ip` command (iproute2) is not installed"
    if out.returncode:
        return f"`ip netns add` failed (needs root / CAP_SYS_ADMIN): {out.stderr.strip()}"
    ip("netns", "delete", probe, check=False)
    return None


class HostPair:
    def __init__(self):
        self.tag = f"khperf{os.getpid()}"
        self.created: list[str] = []
        try:
            for host in HOSTS:
                ip("netns", "add", self.ns(host))
                self.created.append(self.ns(host))
                ip("link", "set", "lo", "up", ns=self.ns(host))
            ip("link", "add", "eth0", "type", "veth", "peer", "name", "eth1", "netns", self.ns("b"), ns=self.ns("a"))
            ip("link", "set", "eth1", "name", "eth0", ns=self.ns("b"))
            for host in HOSTS:
                ip("addr", "add", f"{self.address(host)}/24", "dev", "eth0", ns=self.ns(host))
                ip("link", "set", "eth0", "up", ns=self.ns(host))
        except Exception:
            self.close()
            raise

    def ns(self, host: str) -> str:
        return f"{self.tag}-{host}"

    def address(self, host: str) -> str:
        return f"{SUBNET}.{HOSTS.index(host) + 1}"

    def prefix(self, host: str) -> list[str]:
        return ["ip", "netns", "exec", self.ns(host)]

    def wait_port(self, host: str, port: int, timeout: float = 15.0) -> bool:
        """Whether ``host:port`` accepts a TCP connect from inside ``host`` within ``timeout``."""
        code = ("import socket,sys,time\nend=time.monotonic()+float(sys.argv[3])\nwhile time.monotonic()<end:\n"
                " try: socket.create_connection((sys.argv[1],int(sys.argv[2])),timeout=0.2); sys.exit(0)\n"
                " except OSError: time.sleep(0.05)\nsys.exit(1)")
        out = subprocess.run([*self.prefix(host), sys.executable, "-c", code, self.address(host), str(port),
                              str(timeout)], capture_output=True, timeout=timeout + 10)
        return out.returncode == 0

    def close(self) -> None:
        for name in reversed(self.created):
            ip("netns", "delete", name, check=False)
        self.created.clear()

    def __enter__(self) -> HostPair:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
