# E4 (paper Sec. 5.6, Fig. 12): error in the estimated deadtime T^_d of the stabilizer.
experiment: E4
title: Error in the estimated deadtime (stabilizer 36, B_x = 1e4)
paper: best near T^_d = T_d; underestimates oscillate; overestimates leave a steady-state error (visible at 13-18 s)
scenario:
  controller: {stabilizer_enabled: true, proxy_viscosity: 1.0e4}
  plant: {preset: paper_lab, environment: rubber}
  start_time: 2.0
  duration: 22.0
  target: {steps: {levels: [0.0, 200.0, 700.0, 200.0, 700.0], times: [0.0, 2.0, 7.0, 12.0, 17.0]}}
runs:
  - {label: 'Td=0.3 est=0.0', deadtime: 0.3, controller: {estimated_deadtime: 0.0}}
  - {label: 'Td=0.3 est=0.1', deadtime: 0.3, controller: {estimated_deadtime: 0.1}}
  - {label: 'Td=0.3 est=0.2', deadtime: 0.3, controller: {estimated_deadtime: 0.2}}
  - {label: 'Td=0.3 est=0.3', deadtime: 0.3, controller: {estimated_deadtime: 0.3}}
  - {label: 'Td=0.3 est=0.4', deadtime: 0.3, controller: {estimated_deadtime: 0.4}}
  - {label: 'Td=0.3 est=0.5', deadtime: 0.3, controller: {estimated_deadtime: 0.5}}
  - {label: 'Td=0.3 est=0.6', deadtime: 0.3, controller: {estimated_deadtime: 0.6}}
  - {label: 'Td=0.6 est=0.3', deadtime: 0.6, controller: {estimated_deadtime: 0.3}}
  - {label: 'Td=0.6 est=0.4', deadtime: 0.6, controller: {estimated_deadtime: 0.4}}
  - {label: 'Td=0.6 est=0.5', deadtime: 0.6, controller: {estimated_deadtime: 0.5}}
  - {label: 'Td=0.6 est=0.6', deadtime: 0.6, controller: {estimated_deadtime: 0.6}}
  - {label: 'Td=0.6 est=0.7', deadtime: 0.6, controller: {estimated_deadtime: 0.7}}
  - {label: 'Td=0.6 est=0.8', deadtime: 0.6, controller: {estimated_deadtime: 0.8}}
  - {label: 'Td=0.6 est=0.9', deadtime: 0.6, controller: {estimated_deadtime: 0.9}}
