"""Frame -> sample pipelines, per-shard tasks, executors and resume."""
