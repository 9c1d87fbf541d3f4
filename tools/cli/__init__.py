"""khepera.tools.cli: The ``khepera`` command line: one click layer over the services and tools."""
