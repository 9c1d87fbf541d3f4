"""khepera.tools.fleet: Many robots on one zenoh network: the service specs, network namespaces, the report."""
