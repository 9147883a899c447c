# The identification run (algorithm 'identify', hydro_force_control/excitation.py), to record
# and fit with `identify` (docs/identify.md): open-loop valve pulses of both signs in free
# space behind the start position, a slow guarded approach to contact, press steps to 200 N,
# 700 N and 450 N, and a release. Every motion is a move and wait, so it runs with any deadtime
# up to max_wait; no relief or end stop is reached. It takes ~25 s here (T_d = 0.33 s), up to
# ~40 s on the slowest plants of docs/identify.md.
#   bringup --scenario config/scenarios/identify.yaml --lockstep --record out/id_bag
#   identify out/id_bag --out out/id
# The controller values below matter only through `period`; the run sets its own commands
# and force levels (the target is not used). The options are the defaults, listed to show
# what a machine may need changed (config/identify_controller.yaml is the same run as a
# params file for `ros2 launch` and `ros2 run`).
scenario:
  name: identify
  deadtime: 0.3
  start_time: 0.5
  duration: 40.0
  plant: {preset: paper_lab, environment: rubber}
  target: {steps: {levels: [0.0], times: [0.0]}}
  algorithm:
    name: identify
    amplitude_min: 0.01
    amplitude_max: 0.1
    amplitude_count: 5.0
    pulse_time: 0.4
    pulse_travel: 0.01
    travel: 0.05
    max_wait: 2.0
    approach_margin: 0.001
    approach_speed: 0.0004
    approach_travel: 0.01
    contact_force: 60.0
    force_low: 200.0
    force_high: 700.0
    stiffness_max: 2.0e6
