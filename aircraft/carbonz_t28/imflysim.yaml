type: fixed_wing
description: "E-flite Carbon-Z T-28 (the ALFA dataset's airframe): 1.98 m / 5.8 kg electric low-wing warbird, tricycle gear, 1000 W motor, 14.75 in prop; imfly_fw's inner loops. JSBSim sign convention: aileron +1 = right roll, elevator +1 = nose DOWN, rudder +1 = nose LEFT."
span_m: 1.98
mass_kg: 5.8
actuators:              # in PX4 output order (AERT: aileron, elevator, rudder, throttle)
  - {name: aileron, property: fcs/aileron-cmd-norm, min: -1, max: 1}
  - {name: elevator, property: fcs/elevator-cmd-norm, min: -1, max: 1}
  - {name: rudder, property: fcs/rudder-cmd-norm, min: -1, max: 1}
  - {name: throttle, property: "fcs/throttle-cmd-norm[0]", min: 0, max: 1}
positions:              # what the snapshot reports as control positions (normalized)
  aileron: fcs/aileron-pos-norm
  elevator: fcs/elevator-pos-norm
  rudder: fcs/rudder-pos-norm
  throttle: "fcs/throttle-pos-norm[0]"
cruise_airspeed_mps: 16   # ALFA's commanded airspeed
stall_airspeed_mps: 10.5  # 1 g, sea level: sqrt(2 W / (rho S CLmax)) = 10.3 m/s, CLmax 1.30
max_descent_mps: 3.0      # impact beyond this vertical speed at ground contact = crash (gear limit, estimate)
electric_power_max_w: 1330.0  # E-flite Power 60 on 6S: ~60 A burst x 22.2 V (the motor file: 1000 W shaft at ~75 %)
