"""khepera.services.node: The node: a service core's interface, the zenoh runner (the only zenoh code), the in-process bus."""
