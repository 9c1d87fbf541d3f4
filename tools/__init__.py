"""khepera.tools."""
