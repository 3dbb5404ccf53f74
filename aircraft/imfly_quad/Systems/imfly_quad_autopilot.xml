<?xml version="1.0"?>
<!--
  IMFlySim multicopter inner loops (PX4 mc_att_control + mc_rate_control + quad-X mixer),
  run by JSBSim at the physics rate. The Python outer loops (backend/imflysim/autopilot/)
  write the setpoints and gains below once per snapshot period.

  Setpoints (written by the autopilot):
    ap/enable            1 = these loops drive fcs/motor-cmd-norm[0..3]; 0 = pass-through
                         (whatever was written to fcs/motor-cmd-norm[i] stays: direct control)
    ap/armed             0 = motors stopped (disarmed)
    ap/rate-mode         0 = attitude setpoints; 1 = body-rate setpoints (offboard rates)
    ap/roll-sp-rad, ap/pitch-sp-rad       attitude setpoint (Euler, rad)
    ap/rollrate-sp-radps, ap/pitchrate-sp-radps  body-rate setpoints in rate mode
    ap/yawrate-sp-radps  body yaw-rate setpoint (the yaw P loop runs in Python)
    ap/thrust-sp-norm    collective thrust 0..1
  Gains (PX4 parameters): ap/mc/roll-p (MC_ROLL_P), ap/mc/pitch-p, ap/mc/rollrate-{p,i,d},
    ap/mc/pitchrate-{p,i,d}, ap/mc/yawrate-{p,i}, ap/mc/rollrate-max-radps, ...

  Measurements: attitude/phi-rad, attitude/theta-rad, velocities/{p,q,r}-rad_sec and
  accelerations/{p,q}dot-rad_sec2 (truth). The sensors issue can swap these for the
  outputs of JSBSim <sensor> components (noise, bias, lag) without touching the loops.

  Attitude error uses Euler angles (PX4 uses the quaternion error; identical for the
  small tilt angles of position control). D acts on the measured rate (derivative of
  the measurement, like PX4), via the angular acceleration JSBSim already computes.

  The roll and pitch rate setpoints are computed inside the rate errors (one function each, the same
  operations in the same order as a setpoint function and an error function reading it:
  tests/test_quad_model_folded.py flies this file against tests/data/imfly_quad_autopilot_reference.xml).

  Mixer: PX4 quad-X, motor1 front-right CCW, motor2 rear-left CCW, motor3 front-left CW,
  motor4 rear-right CW; roll/pitch scale 0.5, yaw scale 1.0 (normalised torque → motor).
-->
<system name="imfly_quad_autopilot">
  <property value="0">ap/enable</property>
  <property value="0">ap/armed</property>
  <property value="0">ap/rate-mode</property>
  <property value="0">ap/roll-sp-rad</property>
  <property value="0">ap/pitch-sp-rad</property>
  <property value="0">ap/rollrate-sp-radps</property>
  <property value="0">ap/pitchrate-sp-radps</property>
  <property value="0">ap/yawrate-sp-radps</property>
  <property value="0">ap/thrust-sp-norm</property>
  <property value="0">ap/mc/idle-norm</property>
  <property value="6.5">ap/mc/roll-p</property>
  <property value="6.5">ap/mc/pitch-p</property>
  <property value="3.84">ap/mc/rollrate-max-radps</property>
  <property value="3.84">ap/mc/pitchrate-max-radps</property>
  <property value="0.15">ap/mc/rollrate-p</property>
  <property value="0.2">ap/mc/rollrate-i</property>
  <property value="0.003">ap/mc/rollrate-d</property>
  <property value="0.15">ap/mc/pitchrate-p</property>
  <property value="0.2">ap/mc/pitchrate-i</property>
  <property value="0.003">ap/mc/pitchrate-d</property>
  <property value="0.2">ap/mc/yawrate-p</property>
  <property value="0.1">ap/mc/yawrate-i</property>
  <property value="0">ap/mc/i-trigger</property>  <!-- -1 resets the integrators, 0 runs them -->

  <channel name="MC rate setpoints">
    <fcs_function name="ap/mc/rollrate-err">
      <function>
        <difference>
          <ifthen>
            <eq> <property>ap/rate-mode</property> <value>1</value> </eq>
            <property>ap/rollrate-sp-radps</property>
            <max> <min>
              <product> <property>ap/mc/roll-p</property>
                <difference> <property>ap/roll-sp-rad</property> <property>attitude/phi-rad</property> </difference>
              </product>
              <property>ap/mc/rollrate-max-radps</property> </min>
              <product> <value>-1</value> <property>ap/mc/rollrate-max-radps</property> </product>
            </max>
          </ifthen>
          <property>velocities/p-rad_sec</property>
        </difference>
      </function>
    </fcs_function>
    <fcs_function name="ap/mc/pitchrate-err">
      <function>
        <difference>
          <ifthen>
            <eq> <property>ap/rate-mode</property> <value>1</value> </eq>
            <property>ap/pitchrate-sp-radps</property>
            <max> <min>
              <product> <property>ap/mc/pitch-p</property>
                <difference> <property>ap/pitch-sp-rad</property> <property>attitude/theta-rad</property> </difference>
              </product>
              <property>ap/mc/pitchrate-max-radps</property> </min>
              <product> <value>-1</value> <property>ap/mc/pitchrate-max-radps</property> </product>
            </max>
          </ifthen>
          <property>velocities/q-rad_sec</property>
        </difference>
      </function>
    </fcs_function>
    <fcs_function name="ap/mc/yawrate-err">
      <function> <difference> <property>ap/yawrate-sp-radps</property> <property>velocities/r-rad_sec</property> </difference> </function>
    </fcs_function>
  </channel>

  <channel name="MC rate PID">
    <pid name="ap/mc/roll-pi">
      <input>ap/mc/rollrate-err</input>
      <kp>ap/mc/rollrate-p</kp>
      <ki>ap/mc/rollrate-i</ki>
      <trigger>ap/mc/i-trigger</trigger>
      <clipto> <min>-1</min> <max>1</max> </clipto>
    </pid>
    <pid name="ap/mc/pitch-pi">
      <input>ap/mc/pitchrate-err</input>
      <kp>ap/mc/pitchrate-p</kp>
      <ki>ap/mc/pitchrate-i</ki>
      <trigger>ap/mc/i-trigger</trigger>
      <clipto> <min>-1</min> <max>1</max> </clipto>
    </pid>
    <pid name="ap/mc/yaw-pi">
      <input>ap/mc/yawrate-err</input>
      <kp>ap/mc/yawrate-p</kp>
      <ki>ap/mc/yawrate-i</ki>
      <trigger>ap/mc/i-trigger</trigger>
      <clipto> <min>-0.5</min> <max>0.5</max> </clipto>
    </pid>
    <!-- normalised torques: PI on the rate error minus D on the measured angular acceleration -->
    <fcs_function name="ap/mc/roll-cmd">
      <function> <difference> <property>ap/mc/roll-pi</property>
        <product> <property>ap/mc/rollrate-d</property> <property>accelerations/pdot-rad_sec2</property> </product>
      </difference> </function>
    </fcs_function>
    <fcs_function name="ap/mc/pitch-cmd">
      <function> <difference> <property>ap/mc/pitch-pi</property>
        <product> <property>ap/mc/pitchrate-d</property> <property>accelerations/qdot-rad_sec2</property> </product>
      </difference> </function>
    </fcs_function>
    <fcs_function name="ap/mc/thrust-cmd">
      <function> <ifthen> <eq> <property>ap/armed</property> <value>1</value> </eq>
        <max> <property>ap/thrust-sp-norm</property> <property>ap/mc/idle-norm</property> </max>
        <value>0</value>
      </ifthen> </function>
    </fcs_function>
  </channel>

  <channel name="MC quad-X mixer">
    <!-- motor = T + 0.5 (∓roll ± pitch) ± yaw; disarmed: 0; ap/enable 0: leave the command alone -->
    <fcs_function name="ap/mc/motor1">
      <function> <ifthen> <eq> <property>ap/enable</property> <value>1</value> </eq>
        <product> <property>ap/armed</property> <sum> <property>ap/mc/thrust-cmd</property>
          <product> <value>-0.5</value> <property>ap/mc/roll-cmd</property> </product>
          <product> <value>0.5</value> <property>ap/mc/pitch-cmd</property> </product>
          <property>ap/mc/yaw-pi</property> </sum> </product>
        <property>fcs/motor-cmd-norm[0]</property>
      </ifthen> </function>
      <output>fcs/motor-cmd-norm[0]</output>
    </fcs_function>
    <fcs_function name="ap/mc/motor2">
      <function> <ifthen> <eq> <property>ap/enable</property> <value>1</value> </eq>
        <product> <property>ap/armed</property> <sum> <property>ap/mc/thrust-cmd</property>
          <product> <value>0.5</value> <property>ap/mc/roll-cmd</property> </product>
          <product> <value>-0.5</value> <property>ap/mc/pitch-cmd</property> </product>
          <property>ap/mc/yaw-pi</property> </sum> </product>
        <property>fcs/motor-cmd-norm[1]</property>
      </ifthen> </function>
      <output>fcs/motor-cmd-norm[1]</output>
    </fcs_function>
    <fcs_function name="ap/mc/motor3">
      <function> <ifthen> <eq> <property>ap/enable</property> <value>1</value> </eq>
        <product> <property>ap/armed</property> <sum> <property>ap/mc/thrust-cmd</property>
          <product> <value>0.5</value> <property>ap/mc/roll-cmd</property> </product>
          <product> <value>0.5</value> <property>ap/mc/pitch-cmd</property> </product>
          <product> <value>-1</value> <property>ap/mc/yaw-pi</property> </product> </sum> </product>
        <property>fcs/motor-cmd-norm[2]</property>
      </ifthen> </function>
      <output>fcs/motor-cmd-norm[2]</output>
    </fcs_function>
    <fcs_function name="ap/mc/motor4">
      <function> <ifthen> <eq> <property>ap/enable</property> <value>1</value> </eq>
        <product> <property>ap/armed</property> <sum> <property>ap/mc/thrust-cmd</property>
          <product> <value>-0.5</value> <property>ap/mc/roll-cmd</property> </product>
          <product> <value>-0.5</value> <property>ap/mc/pitch-cmd</property> </product>
          <product> <value>-1</value> <property>ap/mc/yaw-pi</property> </product> </sum> </product>
        <property>fcs/motor-cmd-norm[3]</property>
      </ifthen> </function>
      <output>fcs/motor-cmd-norm[3]</output>
    </fcs_function>
  </channel>
</system>
