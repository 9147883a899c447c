# E3 (paper Sec. 5.5, Fig. 11): the stabilizer-embedded controller (36) with B_x = 1e4 and
# T^_d = T_d, against (13) alone at 0.3 s; plus the steel plate at 0.6 s (mentioned in the text).
experiment: E3
title: Stabilizer (36) with software deadtime, B_x = 1e4
paper: without the stabilizer the rod bounces off the block; with it stable at 0.3 and 0.6 s (0.6 less accurate); 1.2 s oscillates larger and slower but does not diverge; v stays within [v_N, v_P]; steel at 0.6 s stable with more overshoot
scenario:
  controller: {stabilizer_enabled: true, proxy_viscosity: 1.0e4}
  plant: {preset: paper_lab, environment: rubber}
  start_time: 2.0
  duration: 22.0
  target: {steps: {levels: [0.0, 200.0, 700.0, 200.0, 700.0], times: [0.0, 2.0, 7.0, 12.0, 17.0]}}
runs:
  - {label: 'Td=0.3 no stabilizer', deadtime: 0.3, controller: {stabilizer_enabled: false}}
  - {label: 'Td=0.3', deadtime: 0.3, controller: {estimated_deadtime: 0.3}}
  - {label: 'Td=0.6', deadtime: 0.6, controller: {estimated_deadtime: 0.6}}
  - {label: 'Td=1.2', deadtime: 1.2, controller: {estimated_deadtime: 1.2}}
  - label: 'Td=0.6 steel'
    deadtime: 0.6
    controller: {estimated_deadtime: 0.6}
    plant: {preset: paper_lab, environment: steel}
