"""Many runs: discovery, manifest and tags, cache, executors and aggregation (no drawing)."""
