type: multicopter
description: "Bitcraze Crazyflie 2.1 (the NanoBench airframe): 27 g nano quadrotor, 92 mm diagonal, brushed motors on 1S; Bitcraze's thrust curve (motor volts = battery volts x PWM ratio), Foerster's inertia; imfly_quad's inner loops. PX4 quad-X order: motor1 front-right CCW (CF M1), motor2 rear-left CCW (M3), motor3 front-left CW (M4), motor4 rear-right CW (M2)."
diagonal_m: 0.092
mass_kg: 0.027
actuators:              # in PX4 output order; the command is the PWM ratio (0..1 = 0..65535)
  - {name: motor1, property: "fcs/motor-cmd-norm[0]", min: 0, max: 1}
  - {name: motor2, property: "fcs/motor-cmd-norm[1]", min: 0, max: 1}
  - {name: motor3, property: "fcs/motor-cmd-norm[2]", min: 0, max: 1}
  - {name: motor4, property: "fcs/motor-cmd-norm[3]", min: 0, max: 1}
positions:              # what the snapshot reports as control positions (normalized)
  motor1: "fcs/motor-pos-norm[0]"
  motor2: "fcs/motor-pos-norm[1]"
  motor3: "fcs/motor-pos-norm[2]"
  motor4: "fcs/motor-pos-norm[3]"
hover_throttle: 0.80      # 0.0662 N per motor (27 g) on the identified thrust (k v^n, aircraft/README.md) at 3.7 V: 0.797
max_descent_mps: 1.5      # impact beyond this vertical speed at ground contact = crash (estimate)
electric_power_max_w: 9.0 # the battery model's P_max u^1.5: Bitcraze's 7 min flight on the 250 mAh 1S cell, hover at 0.8
