# E1 (paper Sec. 5.3, Fig. 9): controller (13) without the stabilizer, only the rig's own
# deadtime; rubber block and steel plate with the same parameters.
experiment: E1
title: Force controller (13), rig deadtime only, rubber and steel
paper: converges on both; settling 0.5-1.0 s; position swing ~1.0 mm rubber, ~0.5 mm steel
scenario:
  controller: {stabilizer_enabled: false}
  plant: {preset: paper_lab, environment: rubber}
  deadtime: 0.0
  start_time: 2.0
  duration: 22.0
  target: {steps: {levels: [0.0, 200.0, 700.0, 200.0, 700.0], times: [0.0, 2.0, 7.0, 12.0, 17.0]}}
runs:
  - label: rubber
    plant: {preset: paper_lab, environment: rubber}
  - label: steel
    plant: {preset: paper_lab, environment: steel}
