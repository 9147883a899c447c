# E5 (paper Sec. 5.7, Fig. 13): chirp target, period 8.0 s -> 2.5 s by -0.1 s per cycle
# (56 cycles, 294 s), amplitude 300 N about 500 N (the paper gives no amplitude).
experiment: E5
title: Chirp tracking, 0.125 Hz to 0.4 Hz
paper: (a) (13) without software deadtime tracks closely over the whole range; (b) (36) with T_d = T^_d = 0.6 s lags, amplitude shrinks above 0.25 Hz, stays stable
scenario:
  plant: {preset: paper_lab, environment: rubber}
  start_time: 2.0
  duration: 300.0
  target:
    chirp: {offset: 500.0, amplitude: 300.0, first_period: 8.0, last_period: 2.5, period_step: 0.1, start: 5.0}
runs:
  - {label: '(a) controller 13, no deadtime', deadtime: 0.0, controller: {stabilizer_enabled: false}}
  - label: '(b) stabilizer, Td=0.6'
    deadtime: 0.6
    controller: {stabilizer_enabled: true, estimated_deadtime: 0.6}
