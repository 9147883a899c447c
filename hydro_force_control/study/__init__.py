"""Studies on top of the core and the simulation: metrics, experiments, comparison."""
