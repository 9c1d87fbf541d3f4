"""Serve the simulated Khepera over a pseudo-terminal or TCP, with fault injection.

`PtyServer(world).start()` opens a pty pair; clients open `.path` (or the `link=`
symlink) with pyserial at any baud rate, 8N2. `SocketServer(world).start()` serves
the same protocol for `serial.serial_for_url(server.url)` (`socket://host:port`).
"""
from __future__ import annotations

import os
import select
import signal
import socket
import threading
import time
import tty
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from khepera.sim.khepera_protocol import NOT_FOUND, KheperaProtocol
from khepera.sim.world import World

MAX_LINE = 256  # [bytes] longer lines are dropped and answered "Command not found"


@dataclass
class Faults:
    """Reply faults for driver tests; probabilities per reply, mutable at run time."""

    garble: float = 0.0  # replace the reply with random bytes
    drop: float = 0.0  # send nothing (a silent robot)
    truncate: float = 0.0  # cut the reply short (no CR LF)
    delay: float = 0.0  # [s] wait before every reply
    seed: int | None = None

    def __post_init__(self):
        self.rng = np.random.default_rng(self.seed)

    def apply(self, reply: bytes) -> bytes:
        if not reply:
            return reply
        if self.delay > 0:
            time.sleep(self.delay)
        if self.drop and self.rng.random() < self.drop:
            return b""
        if self.garble and self.rng.random() < self.garble:
            return self.rng.integers(0, 256, len(reply), dtype=np.uint8).tobytes()
        if self.truncate and self.rng.random() < self.truncate:
            return reply[: int(self.rng.integers(0, len(reply) - 1))]
        return reply


class LineSession:
    """Bytes in -> replies out: splits on CR/LF, caps the line length."""

    def __init__(self, protocol: KheperaProtocol, faults: Faults, max_line: int = MAX_LINE):
        self.protocol, self.faults, self.max_line = protocol, faults, max_line
        self._buf = bytearray()
        self._overflow = False

    def feed(self, data: bytes) -> bytes:
        out = bytearray()
        for byte in data:
            if byte in (10, 13):
                if self._overflow:
                    reply = NOT_FOUND
                else:
                    reply = self.protocol.handle(bytes(self._buf))
                self._buf.clear()
                self._overflow = False
                out += self.faults.apply(reply)
            elif len(self._buf) >= self.max_line:
                self._overflow = True
                self._buf.clear()
            elif not self._overflow:
                self._buf.append(byte)
        return bytes(out)


class _Server:
    """Shared thread lifecycle."""

    def __init__(self, world_or_protocol, faults: Faults | None):
        p = world_or_protocol
        self.protocol = p if isinstance(p, KheperaProtocol) else KheperaProtocol(p)
        self.faults = faults or Faults()
        self._thread: threading.Thread | None = None
        self._stop = threading.Event()

    @property
    def world(self) -> World:
        return self.protocol.world

    def _spawn(self, target) -> None:
        self._stop.clear()
        self._thread = threading.Thread(target=target, daemon=True, name=type(self).__name__)
        self._thread.start()

    def _join(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=5.0)
            self._thread = None

    def __enter__(self):
        self.start()
        return self

    def __exit__(self, *exc):
        self.stop()


class PtyServer(_Server):
    """The robot on a pseudo-terminal; `.path` is the slave device."""

    def __init__(self, world_or_protocol, link: str | os.PathLike | None = None,
                 faults: Faults | None = None):
        super().__init__(world_or_protocol, faults)
        self.link = Path(link) if link else None
        self.path: str | None = None
        self._fds: tuple[int, int] | None = None

    def start(self) -> "PtyServer":
        master, slave = os.openpty()
        tty.setraw(slave)
        os.set_blocking(master, False)
        self._fds = (master, slave)  # holding the slave open: clients may close and reopen
        self.path = os.ttyname(slave)
        if self.link is not None:
            if self.link.is_symlink() or self.link.exists():
                self.link.unlink()
            self.link.symlink_to(self.path)
        self._spawn(self._serve)
        return self

    def stop(self) -> None:
        self._join()
        if self._fds is not None:
            for fd in self._fds:
                os.close(fd)
            self._fds = None
        if self.link is not None and self.link.is_symlink():
            self.link.unlink()

    def vanish(self) -> None:
        """The port disappears (cable pulled): close the pty, remove the link."""
        self.stop()

    def reappear(self) -> None:
        """Plug back in: a new pty, the link points at it again."""
        self.start()

    def _serve(self) -> None:
        master = self._fds[0]
        session = LineSession(self.protocol, self.faults)
        while not self._stop.is_set():
            ready, _, _ = select.select([master], [], [], 0.05)
            if not ready:
                continue
            try:
                data = os.read(master, 4096)
            except BlockingIOError:
                continue
            except OSError:  # EIO while no client has the slave open
                time.sleep(0.01)
                continue
            reply = session.feed(data)
            if reply:
                try:
                    os.write(master, reply)
                except (BlockingIOError, OSError):
                    pass  # nobody reads: the reply is lost, like on a real line


class SocketServer(_Server):
    """The robot on TCP, one client at a time; `.url` for serial_for_url."""

    def __init__(self, world_or_protocol, host: str = "127.0.0.1", port: int = 0,
                 faults: Faults | None = None):
        super().__init__(world_or_protocol, faults)
        self.host, self.port = host, port
        self._sock: socket.socket | None = None

    @property
    def url(self) -> str:
        return f"socket://{self.host}:{self.port}"

    def start(self) -> "SocketServer":
        sock = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
        sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        sock.bind((self.host, self.port))
        sock.listen(1)
        sock.settimeout(0.05)
        self._sock, self.port = sock, sock.getsockname()[1]
        self._spawn(self._serve)
        return self

    def stop(self) -> None:
        self._join()
        if self._sock is not None:
            self._sock.close()
            self._sock = None

    def _serve(self) -> None:
        while not self._stop.is_set():
            try:
                conn, _ = self._sock.accept()
            except (socket.timeout, OSError):
                continue
            with conn:
                self._client(conn)

    def _client(self, conn: socket.socket) -> None:
        conn.settimeout(0.05)
        session = LineSession(self.protocol, self.faults)
        while not self._stop.is_set():
            try:
                data = conn.recv(4096)
            except socket.timeout:
                continue
            except OSError:
                return
            if not data:
                return
            reply = session.feed(data)
            if reply:
                try:
                    conn.sendall(reply)
                except OSError:
                    return


def serve(arena: str = "paper", *, link: str | None = None, port: int | None = None,
          seed: int | None = None, noise: bool = True, wheel_limit: int = 127,
          echo=print) -> None:
    """`khepera sim --pty`: the robot on a pty (and on TCP if `port` is given) until
    Ctrl-C. The wheel limit defaults to the hardware's +-127."""
    from khepera.sim.arena import load_arena

    world = World(load_arena(arena), seed=seed, noise=noise, wheel_limit=wheel_limit)
    protocol = KheperaProtocol(world)
    servers: list[_Server] = [PtyServer(protocol, link=link)]
    if port is not None:
        servers.append(SocketServer(protocol, port=port))
    for srv in servers:
        srv.start()
    pty = servers[0]
    echo(f"khepera sim: arena {arena!r} on {pty.path}" + (f" (link {link})" if link else ""))
    if port is not None:
        echo(f"khepera sim: also on {servers[1].url}")
    if threading.current_thread() is threading.main_thread():
        signal.signal(signal.SIGTERM, _interrupt)
    try:
        while True:
            time.sleep(1.0)
    except KeyboardInterrupt:
        pass
    finally:
        for srv in servers:
            srv.stop()


def _interrupt(signum, frame):
    raise KeyboardInterrupt
