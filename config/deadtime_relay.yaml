# Deadtime relay: the paper's 0.3 s software deadtime (Sec. 5.2).
deadtime_relay:
  ros__parameters:
    deadtime: 0.3
    max_queue_length: 10000
    input_timeout: 0.1
    late_tolerance: 0.002
    subscription_depth: 1000
    lockstep: false
    period: 0.01
    diagnostics_period: 1.0
