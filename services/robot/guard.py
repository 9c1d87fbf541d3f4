"""A dead-man's guard for the serial driver: stop the wheels when the driver process dies.

The Khepera I has no watchdog of its own: a driver killed with SIGKILL leaves
the robot driving at its last ``D`` speed until something else talks to it.
``khepera driver`` therefore starts this guard as a separate small process
(before it opens any zenoh session) with a pipe on its standard input. The
guard blocks reading that pipe; the kernel closes it when the driver dies,
however it dies. A driver that stops cleanly writes ``DONE`` first (it has sent
``D,0,0`` itself); otherwise the guard opens the port and sends ``D,0,0``.

    python -m khepera.services.robot.guard PORT BAUD
"""

from __future__ import annotations

import subprocess
import sys
import time

DONE = b"DONE\n"
ATTEMPTS = 5


def stop_wheels(port: str, baud: int) -> bool:
    """Open the port 8N2 and send D,0,0, a few times over half a second; True once a reply came."""
    from khepera.services.robot.link import DriverConfig, open_serial
    from khepera.services.robot.wire import encode_command

    for _ in range(ATTEMPTS):
        try:
            with open_serial(DriverConfig(port=port, baud=baud, reply_timeout=0.1)) as link:
                link.reset_input_buffer()
                link.write(encode_command("D", 0, 0))
                link.flush()
                if link.read_until(b"\n").startswith(b"d"):
                    return True
        except Exception:  # the port may be gone for good: try a few times, then give up
            pass
        time.sleep(0.1)
    return False


def main(argv: list[str]) -> int:
    port, baud = argv[1], int(argv[2])
    last = sys.stdin.buffer.read()  # returns when the driver closed the pipe: exited or died
    if last.endswith(DONE):
        return 0
    ok = stop_wheels(port, baud)
    sys.stderr.write(f"driver guard: the driver died; D,0,0 sent on {port}: {'confirmed' if ok else 'no reply'}\n")
    return 0 if ok else 1


class Guard:
    """The driver's side: start the guard, tell it a clean stop."""

    def __init__(self, port: str, baud: int):
        self.proc = subprocess.Popen([sys.executable, "-m", "khepera.services.robot.guard", port, str(baud)],
                                     stdin=subprocess.PIPE, start_new_session=True)

    def done(self) -> None:
        """The driver stopped the wheels itself: the guard exits without touching the port."""
        try:
            self.proc.stdin.write(DONE)
            self.proc.stdin.close()
        except (BrokenPipeError, OSError):
            pass
        self.proc.wait(timeout=5)


if __name__ == "__main__":
    raise SystemExit(main(sys.argv))
