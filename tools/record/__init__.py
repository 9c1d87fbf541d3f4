"""khepera.tools.record: MCAP recordings: the writer, readers, recovery, conversion, Foxglove channels and plots."""
