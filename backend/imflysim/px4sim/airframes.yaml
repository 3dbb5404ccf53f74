# PX4 airframes the simulator maps onto JSBSim models (docs/px4.md).
#
# HIL_ACTUATOR_CONTROLS.controls[ch] is PX4's output channel ch (= PWM_MAIN_FUNC<ch+1>), as
# PX4's pwm_out_sim publishes it: motors 0..1, servos -1..1 (PWMSim::updateOutputs; a reversible
# motor would be -1..1, none is here; docs/px4.md). Each of the model's actuators
# (by name, in the model's PX4 output order, aircraft/*/imflysim.yaml) is
#   offset + sum(gain * controls[ch] for ch, gain in channels)
# and then clipped to the actuator's range. Channels an airframe does not list are ignored.
10016:
  name: none_iris
  vehicle_type: multicopter
  model: imfly_quad
  source: >-
    PX4-Autopilot ROMFS/px4fmu_common/init.d-posix/airframes/10016_none_iris: PWM_MAIN_FUNC1..4 =
    Motor1..4 (101..104); CA_ROTOR0 front-right (KM +0.05, CCW), ROTOR1 rear-left (CCW), ROTOR2
    front-left (KM -0.05, CW), ROTOR3 rear-right (CW): the order of aircraft/imfly_quad.
  actuators:
    motor1: {channels: {0: 1.0}}
    motor2: {channels: {1: 1.0}}
    motor3: {channels: {2: 1.0}}
    motor4: {channels: {3: 1.0}}
10015:
  name: gazebo-classic_iris
  vehicle_type: multicopter
  model: imfly_quad
  source: >-
    PX4-Autopilot ROMFS/px4fmu_common/init.d-posix/airframes/10015_gazebo-classic_iris: the same
    rotor geometry and PWM_MAIN_FUNC1..4 = Motor1..4 as 10016.
  actuators:
    motor1: {channels: {0: 1.0}}
    motor2: {channels: {1: 1.0}}
    motor3: {channels: {2: 1.0}}
    motor4: {channels: {3: 1.0}}
1030:
  name: gazebo-classic_plane
  vehicle_type: fixed_wing
  model: imfly_fw
  source: >-
    PX4-Autopilot ROMFS/px4fmu_common/init.d-posix/airframes/1030_gazebo-classic_plane (1030_plane
    before PX4 v1.14): PWM_MAIN_FUNC3 = Servo4
    (CA_SV_CS3, rudder, TRQ_Y +1), FUNC4 = Servo5 (left flap), FUNC5 = Motor1, FUNC6 = Servo1
    (CS0 left aileron, TRQ_R -0.5), FUNC7 = Servo2 (CS1 right aileron, TRQ_R +0.5), FUNC8 = Servo3
    (CS2 elevator, TRQ_P +1), FUNC9 = Servo6 (right flap, PWM_MAIN_REV bit 8). PX4's positive
    torques are roll right, pitch up, yaw right; the JSBSim model's aileron +1 rolls right,
    elevator +1 pitches down, rudder +1 yaws left (aircraft/imfly_fw/imflysim.yaml).
  actuators:
    aileron: {channels: {5: -0.5, 6: 0.5}}
    elevator: {channels: {7: -1.0}}
    rudder: {channels: {2: -1.0}}
    throttle: {channels: {4: 1.0}}
4001:
  name: gz_x500
  source: >-
    PX4-Autopilot ROMFS/px4fmu_common/init.d-posix/airframes/4001_gz_x500 (read 2026-12-18): it sets
    PX4_SIMULATOR=gz and SIM_GZ_EN 1, and maps its motors through SIM_GZ_EC_FUNC1..4 (101..104,
    MIN 150, MAX 1000) of PX4's Gazebo bridge; it sets no PWM_MAIN_FUNCn.
  refused: >-
    it runs PX4's Gazebo bridge (PX4_SIMULATOR=gz, SIM_GZ_EN 1), not simulator_mavlink, and maps its motors
    through SIM_GZ_EC_FUNC1..4, which simulator_mavlink never reads; use 10016 (none_iris), the quadrotor
    airframe PX4 flies through simulator_mavlink
