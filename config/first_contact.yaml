# First-contact study (docs/first-contact.md):
#   python -m hydro_force_control.tools.experiments first-contact --out docs/first_contact
#   (make docs quotes its results.json: docs/results/first_contact.json)
# Every controller on every case; one step from 0 to the first target at start_time, held to
# the end of the run. T^_d = T_d (the software deadtime, the paper's convention) and
# K^_r = the environment's stiffness, unless a prior error is applied.
preset: paper_lab
controllers:
  - {label: 'eq. (36)', algorithm: paper, controller: {stabilizer_enabled: true}}
  - {label: 'guard', algorithm: paper,
     controller: {stabilizer_enabled: true, first_contact_guard: true}}
  - {label: 'guard + estimation', algorithm: paper,
     controller: {stabilizer_enabled: true, first_contact_guard: true, estimate_stiffness: true,
                  estimate_deadtime: true}}
  - {label: 'eq. (13)', algorithm: paper, controller: {stabilizer_enabled: false}}
  - {label: 'proxy large B_x', algorithm: proxy_large_bx}
  - {label: 'smith', algorithm: smith}
  - {label: 'admittance', algorithm: admittance}
  - {label: 'pi', algorithm: pi}
# The controller the goals compare against, and the one they are for (also the one run with
# wrong priors).
reference: 'eq. (36)'
recommended: 'guard + estimation'
# The paper's settings (Sec. 5.1).
base:
  controller: {proxy_viscosity: 1.0e4, estimated_mass: 6.0}
  start_time: 2.0
deadtimes: [0.3, 0.6, 1.2]          # software deadtime T_d (s)
environments: [rubber, steel]
targets: [200.0, 500.0]             # the first (and only) step, N
gaps: [0.0002, 0.005]               # rod start short of the block, m
# Prior errors (factors on K^_r and on T^_d), run with `recommended` only.
priors: {stiffness: [0.25, 4.0], deadtime: [0.5, 2.0]}
# Run length: start_time + min(max, settle + 3 T_d + approach_factor * gap K^_r T^_d / f_d):
# room for a guarded approach even when the valve delivers a quarter of the commanded speed.
duration: {settle: 12.0, approach_factor: 4.0, max: 150.0}
# --quick (tests): the same structure, much smaller. Keys replace the ones above.
quick:
  controllers:
    - {label: 'eq. (36)', algorithm: paper, controller: {stabilizer_enabled: true}}
    - {label: 'guard + estimation', algorithm: paper,
       controller: {stabilizer_enabled: true, first_contact_guard: true,
                    estimate_stiffness: true, estimate_deadtime: true}}
  deadtimes: [0.3]
  environments: [rubber]
  targets: [200.0]
  gaps: [0.0002]
  priors: {stiffness: [4.0], deadtime: [0.5]}
  duration: {settle: 8.0, approach_factor: 4.0, max: 14.0}
