"""khepera.tools.perf: Speed: every figure as a ratio to a baseline measured in the same run."""
