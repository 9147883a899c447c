# Simulated plant: preset and environment select every physical default (plant.py);
# list a field here only to override it. Wiring and lockstep settings follow.
plant:
  ros__parameters:
    preset: 'paper_lab'
    environment: 'rubber'
    sensor_rate: 100.0
    command_timeout: 0.1
    lockstep: false
    lockstep_period: 0.01
    lockstep_timeout: 1.0
    lockstep_duration: 0.0
    lockstep_autostart: true
    lockstep_start_delay: 1.0
    diagnostics_period: 1.0
