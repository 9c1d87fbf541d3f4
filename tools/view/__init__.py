"""khepera.tools.view: The live view: the page's model and server, and the Foxglove layout."""
