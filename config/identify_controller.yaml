# The identification run (docs/identify.md) as a controller params file, for ros2 launch and
# ros2 run; the same algorithm and options as config/scenarios/identify.yaml. Load it after
# the machine's own params file (it changes only the algorithm, its options and arming):
#   ros2 run hydro_force_control controller --ros-args --params-file machine.yaml \
#       --params-file <share>/hydro_force_control/config/identify_controller.yaml
#   ros2 launch hydro_force_control sim.launch.py controller_params:=<this file>
# The run starts when the controller is armed: start the recorder first, then
#   ros2 service call /controller/enable std_srvs/srv/SetBool "{data: true}"
controller:
  ros__parameters:
    algorithm: 'identify'
    start_armed: false
    identify.amplitude_min: 0.02
    identify.amplitude_max: 0.1
    identify.amplitude_count: 4.0
    identify.pulse_time: 0.4
    identify.pulse_travel: 0.01
    identify.travel: 0.05
    identify.max_wait: 2.0
    identify.approach_margin: 0.001
    identify.approach_speed: 0.0004
    identify.approach_travel: 0.01
    identify.contact_force: 60.0
    identify.force_low: 200.0
    identify.force_high: 700.0
    identify.stiffness_max: 2000000.0
