"""khepera.sim: the simulated Khepera I (pure core), arenas, and serial emulation."""
from .arena import Arena, load_arena
from .world import MotionConfig, Observation, World

__all__ = ["Arena", "load_arena", "MotionConfig", "Observation", "World"]
