# E2 (paper Sec. 5.4, Fig. 10): controller (13) with a software deadtime and three proxy
# viscosities.
experiment: E2
title: Effect of the proxy viscosity B_x under software deadtime (controller 13)
paper: at 0.3 s a larger B_x converges without large oscillation (5e4 good); at 0.6 s tuning B_x alone cannot give a good response
scenario:
  controller: {stabilizer_enabled: false}
  plant: {preset: paper_lab, environment: rubber}
  start_time: 2.0
  duration: 22.0
  target: {steps: {levels: [0.0, 200.0, 700.0, 200.0, 700.0], times: [0.0, 2.0, 7.0, 12.0, 17.0]}}
runs:
  - {label: 'Td=0.3 Bx=1e4', deadtime: 0.3, controller: {proxy_viscosity: 1.0e4}}
  - {label: 'Td=0.3 Bx=5e4', deadtime: 0.3, controller: {proxy_viscosity: 5.0e4}}
  - {label: 'Td=0.3 Bx=1e5', deadtime: 0.3, controller: {proxy_viscosity: 1.0e5}}
  - {label: 'Td=0.6 Bx=1e4', deadtime: 0.6, controller: {proxy_viscosity: 1.0e4}}
  - {label: 'Td=0.6 Bx=5e4', deadtime: 0.6, controller: {proxy_viscosity: 5.0e4}}
  - {label: 'Td=0.6 Bx=1e5', deadtime: 0.6, controller: {proxy_viscosity: 1.0e5}}
