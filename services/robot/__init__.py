"""khepera.services.robot: The Khepera I itself: its physical constants, the serial wire format, the serial link, the guard."""
