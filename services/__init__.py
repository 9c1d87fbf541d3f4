"""khepera.services."""
