"""Pure computations on run tables (no drawing, no files): contacts and phases, hazard horizon,
braking per pair, controller-state residuals, the per-source summary of ``metrics.json``."""
