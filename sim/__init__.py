"""khepera.sim."""
