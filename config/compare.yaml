# Controller comparison (python -m hydro_force_control.tools.experiments compare --out DIR).
# Every controller runs on every case; the paper_lab plant preset is used unchanged for all.
# Deadtime convention of the paper (docs/paper-notes.md, reading note 3): `deadtime` is the
# software deadtime inserted on top of the rig's own ~0.03 s, and T^_d (estimated_deadtime) is
# set from it.
# Every registered algorithm runs; this list only gives labels and settings (a registered
# algorithm missing here runs under its registry name with its default options).
controllers:
  - {label: 'paper (36)', algorithm: paper, controller: {stabilizer_enabled: true}}
  - {label: 'paper (13)', algorithm: paper, controller: {stabilizer_enabled: false}}
  # Beyond the paper (docs/first-contact.md): the first-contact guard and online K^_r, T^_d.
  - label: 'paper (36) + guard + estimation'
    algorithm: paper
    controller: {stabilizer_enabled: true, first_contact_guard: true, estimate_stiffness: true,
                 estimate_deadtime: true}
  - {label: 'proxy large B_x', algorithm: proxy_large_bx}
  - {label: 'smith', algorithm: smith}
  - {label: 'admittance', algorithm: admittance}
  - {label: 'pi', algorithm: pi}
# The paper's settings (Sec. 5.1): M_x = 8 kg, B_x = 1e4 N s/m, K^_r = 5e5 N/m, M^ = 6 kg.
base:
  controller: {proxy_viscosity: 1.0e4, estimated_stiffness: 5.0e5, estimated_mass: 6.0}
  plant: {preset: paper_lab, environment: rubber}
  start_time: 2.0
  duration: 22.0
  target: {steps: {levels: [0.0, 200.0, 700.0, 200.0, 700.0], times: [0.0, 2.0, 7.0, 12.0, 17.0]}}
# E3 (Fig. 11): T^_d = T_d, the paper's K^_r = 5e5 on both environments ("same parameters").
e3:
  - {label: 'rubber T_d=0.3', environment: rubber, deadtime: 0.3}
  - {label: 'rubber T_d=0.6', environment: rubber, deadtime: 0.6}
  - {label: 'steel T_d=0.6', environment: steel, deadtime: 0.6}
# E4-style sweeps on a shorter profile (0 -> 200 -> 700 -> 200 N): the last plateau shows the
# steady error an overestimate leaves (paper: visible at 13-18 s). K^_r/K_r = 1 and
# T^_d/T_d = 1 use the true plant values (rubber 5e5, steel 1e6 N/m from the preset).
sweep_profile:
  duration: 17.0
  target: {steps: {levels: [0.0, 200.0, 700.0, 200.0], times: [0.0, 2.0, 7.0, 12.0]}}
deadtime_sweep: {deadtime: 0.3, ratios: [0.5, 0.75, 1.0, 1.25, 1.5], environments: [rubber, steel]}
stiffness_sweep: {deadtime: 0.3, ratios: [0.5, 0.75, 1.0, 1.5, 2.0], environments: [rubber, steel]}
# E5(b) (Fig. 13): chirp 8.0 s -> 2.5 s period by -0.1 s, 500 + 300 sin N, T_d = T^_d = 0.6 s.
chirp:
  label: 'E5(b) chirp T_d=0.6'
  environment: rubber
  deadtime: 0.6
  duration: 300.0
  target: {chirp: {offset: 500.0, amplitude: 300.0, first_period: 8.0, last_period: 2.5, period_step: 0.1, start: 5.0}}
# --quick (tests): the same structure, much smaller. Keys replace the ones above.
quick:
  base:
    controller: {proxy_viscosity: 1.0e4, estimated_stiffness: 5.0e5, estimated_mass: 6.0}
    plant: {preset: paper_lab, environment: rubber}
    start_time: 1.0
    duration: 6.0
    target: {steps: {levels: [0.0, 300.0, 600.0], times: [0.0, 1.0, 3.5]}}
  e3:
    - {label: 'rubber T_d=0.3', environment: rubber, deadtime: 0.3}
  sweep_profile:
    duration: 6.0
    target: {steps: {levels: [0.0, 300.0, 600.0], times: [0.0, 1.0, 3.5]}}
  deadtime_sweep: {deadtime: 0.3, ratios: [0.5, 1.5], environments: [rubber]}
  stiffness_sweep: {deadtime: 0.3, ratios: [0.5, 2.0], environments: [steel]}
  chirp:
    label: 'E5(b) chirp T_d=0.6'
    environment: rubber
    deadtime: 0.6
    duration: 10.0
    target: {chirp: {offset: 500.0, amplitude: 300.0, first_period: 4.0, last_period: 3.5, period_step: 0.5, start: 2.0}}
