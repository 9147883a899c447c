"""The simulated machine: plant parameters and presets, the plant, scenarios and the offline loop."""
