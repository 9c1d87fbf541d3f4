"""``khepera sim --pty PATH``: the simulated robot behind a pseudo-terminal, ground truth on zenoh.

A driver (``khepera driver --port PATH``) talks the Khepera I serial protocol to
the pty and publishes the sensors, exactly as with the real robot; the sim
publishes only ``sim/pose`` (at ``rate``) and serves ``srv/reset``. Time is the
wall clock: the world advances by the time elapsed between serial commands.
"""

from __future__ import annotations

import logging

from khepera.protocol import Message, ResetRequest
from khepera.services.node.core import Core
from khepera.services.node.zconfig import ZenohOptions

from khepera.sim.arena import load_arena
from khepera.sim.khepera_protocol import KheperaProtocol
from khepera.sim.pty_server import PtyServer
from khepera.sim.service import SimConfig, observation_messages, reset_world
from khepera.sim.world import World

log = logging.getLogger(__name__)


class PtySimCore(Core):
    """Publishes the ground truth of a world that a serial emulation drives."""

    name = "sim"

    def __init__(self, config: SimConfig, protocol: KheperaProtocol):
        self.config, self.protocol, self.world = config, protocol, protocol.world
        self.tick_period = 1.0 / config.rate

    def on_tick(self, now: float) -> list[Message]:
        with self.protocol.lock:  # the pty thread steps the same world
            self.protocol.sync()
            obs = self.world.observe()
        return observation_messages(obs, self.world.collisions, sensors=False)

    def requests(self):
        return {ResetRequest: self._locked_reset}

    def _locked_reset(self, req: ResetRequest) -> dict:
        with self.protocol.lock:  # the same srv/reset as the zenoh sim
            return reset_world(self.world, req)[0]

    def stats(self) -> dict:
        return {"sim_time": self.world.time, "collisions": self.world.collisions, "leds": list(self.protocol.leds)}


def run_pty(config: SimConfig, zopts: ZenohOptions, link: str) -> None:
    """Serve the pty until SIGINT / SIGTERM."""
    from khepera.services.node.runtime import run_service

    world = World(load_arena(config.arena), seed=config.seed, noise=config.noise, wheel_limit=127)
    protocol = KheperaProtocol(world)
    server = PtyServer(protocol, link=link).start()
    log.info("Khepera I serial protocol on %s (linked at %s)", server.path, link)
    try:
        run_service(PtySimCore(config, protocol), zopts)
    finally:
        server.stop()
