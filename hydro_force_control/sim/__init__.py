"""The simulated machine: plant parameters and presets, the plant, scenarios, the offline loop."""
