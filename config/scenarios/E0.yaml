# E0 (paper Sec. 5.2, Fig. 8): deadtime at the onset of motion in free space.
# Open-loop valve steps u = -1 (retraction) and u = +1 (extension); the paper sees ~0.03 s from
# command to motion in both directions (spool lag plus transport delay of the rig).
experiment: E0
title: Deadtime at motion onset (free space, open-loop u = -1 and u = +1)
paper: motion starts about 0.03 s after the command, in both directions
scenario:
  plant: {preset: paper_lab, environment: free}
  start_time: 0.0
  duration: 1.0
runs:
  - label: u=-1
    command: {steps: {levels: [0.0, -1.0, 0.0], times: [0.0, 0.2, 0.3]}}
  - label: u=+1
    command: {steps: {levels: [0.0, 1.0, 0.0], times: [0.0, 0.2, 0.3]}}
