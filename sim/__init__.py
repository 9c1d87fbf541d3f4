"""khepera.sim: the simulated Khepera I (pure core), arenas, and serial emulation."""
from khepera.sim.arena import Arena, load_arena
from khepera.sim.world import MotionConfig, Observation, World

__all__ = ["Arena", "load_arena", "MotionConfig", "Observation", "World"]
