"""Several robots' services in one OS process: one zenoh session, one ``ServiceRunner`` thread per core.

``run_services`` is ``run_service`` for a list of ``(robot, core)`` pairs: the
process opens one session; each core gets a bus of its own robot on that
session (``Bus.share``: its keys under ``khepera/<robot>/``, its own seq
counters, stats and liveliness token) and its own runner loop in a thread, so
each core still sees one queue and one thread, as in its own process. SIGINT /
SIGTERM, or one loop dying, stop them all.
"""

from __future__ import annotations

import logging
import threading

from khepera.services.node.core import Core
from khepera.services.node.runtime import Bus, ServiceRunner, install_stop_handlers
from khepera.services.node.zconfig import ZenohOptions

log = logging.getLogger("khepera.multi_runner")


def _run_guarded(runner: ServiceRunner, failed: list[str], stop: threading.Event) -> None:
    try:
        runner.run()
    except Exception:
        log.exception("%s on %s died: stopping the process", runner.core.name, runner.bus.robot)
        failed.append(f"{runner.core.name}@{runner.bus.robot}")
        stop.set()


def run_services(cores: list[tuple[str, Core]], opts: ZenohOptions, stop: threading.Event | None = None) -> list[str]:
    """Run every ``(robot, core)`` until SIGINT / SIGTERM (or ``stop``); the cores whose loop died."""
    stop = stop or threading.Event()
    install_stop_handlers(stop)
    failed: list[str] = []
    with Bus(opts, service="host") as root:
        buses = [root.share(robot, core.name) for robot, core in cores]
        threads = [threading.Thread(target=_run_guarded, args=(ServiceRunner(core, bus, stop), failed, stop),
                                    name=f"{core.name}-{robot}", daemon=True)
                   for (robot, core), bus in zip(cores, buses)]
        for t in threads:
            t.start()
        while not stop.wait(0.5):  # the main thread stays free for the signal handlers
            pass
        for t in threads:
            t.join(timeout=10.0)
        for bus in buses:
            bus.close()
    return failed
