"""khepera.tools.bench: Learning quality: arenas x seeds x policies on the real cores in-process, baselines, planner, tables."""
