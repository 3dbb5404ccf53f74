<?xml version="1.0"?>
<!--
  IMFlySim quadrotor ("imfly_quad"): F450-class, 1.5 kg, 450 mm motor-to-motor
  diagonal, 10 in propellers, PX4 quad-X motor order.

  Rotor model (IMFlySim paper), applied per rotor i as JSBSim external reactions:
      F_i   = C_T   * rho * n_max^2 * D^4 * u_i              [N]
      tau_i = C_pow * rho * n_max^2 * D^5 * u_i / (2 pi)     [N m]
  u_i = fcs/motor-pos-norm[i] (0..1, first-order lag of fcs/motor-cmd-norm[i]),
  rho = atmosphere/rho-slugs_ft3 converted to kg/m^3 (x 515.378818), n_max in rev/s,
  D in m. Results are converted to lbf / lbf ft (JSBSim internal units) before
  they are applied (rotors/motorN/thrust-lbf, rotors/motorN/torque-lbft).
  C_T = 0.1185, C_pow = 0.048: UIUC Propeller Data Site vol. 1, APC Slow Flyer 10x4.7,
  static test (apcsf_10x4.7_static_kt0835), average over 2377-6528 rpm.
  n_max = 6528 rpm = 108.80 rev/s: top of that measured range.  D = 0.254 m.

  Motor order / spin (seen from above), PX4 quad-X:
    motor1 idx0 front-right CCW | motor2 idx1 rear-left CCW
    motor3 idx2 front-left  CW  | motor4 idx3 rear-right CW
  Structural frame: X aft, Y right, Z up; origin = CG.
  All sources and measured figures: aircraft/README.md.
-->
<fdm_config name="imfly_quad" version="2.0" release="BETA"
            xmlns:xsi="http://www.w3.org/2001/XMLSchema-instance"
            xsi:noNamespaceSchemaLocation="http://jsbsim.sourceforge.net/JSBSim.xsd">

  <fileheader>
    <author>IMFlySim</author>
    <filecreationdate>2024-01-01</filecreationdate>
    <version>1.0</version>
    <description>F450-class quadrotor for IMFlySim, paper rotor model</description>
    <reference refID="UIUC-PropDB" author="J. B. Brandt, M. S. Selig"
               title="Propeller Performance Data at Low Reynolds Numbers (UIUC Propeller Data Site, vol. 1)"
               date="2011"/>
  </fileheader>

  <metrics>
    <wingarea unit="M2"> 0.04 </wingarea>   <!-- reference area = frontal CdA reference -->
    <wingspan unit="M"> 0.45 </wingspan>
    <chord unit="M"> 0.20 </chord>
    <htailarea unit="M2"> 0 </htailarea>
    <htailarm unit="M"> 0 </htailarm>
    <vtailarea unit="M2"> 0 </vtailarea>
    <vtailarm unit="M"> 0 </vtailarm>
    <location name="AERORP" unit="M"> <x> 0 </x> <y> 0 </y> <z> 0 </z> </location>
    <location name="EYEPOINT" unit="M"> <x> -0.05 </x> <y> 0 </y> <z> 0 </z> </location>
    <location name="VRP" unit="M"> <x> 0 </x> <y> 0 </y> <z> 0 </z> </location>
  </metrics>

  <mass_balance>
    <!-- component build-up: 4 x (motor+prop+ESC 0.07 kg) at 0.225 m, 4 arms 0.045 kg,
         0.9 kg central body (battery, plates, electronics) as a 0.14x0.14x0.08 m box -->
    <ixx unit="KG*M2"> 0.012 </ixx>
    <iyy unit="KG*M2"> 0.012 </iyy>
    <izz unit="KG*M2"> 0.022 </izz>
    <ixy unit="KG*M2"> 0 </ixy>
    <ixz unit="KG*M2"> 0 </ixz>
    <iyz unit="KG*M2"> 0 </iyz>
    <emptywt unit="KG"> 1.5 </emptywt>
    <location name="CG" unit="M"> <x> 0 </x> <y> 0 </y> <z> 0 </z> </location>
  </mass_balance>

  <ground_reactions>
    <contact type="BOGEY" name="LEG_FRONT_LEFT">
      <location unit="M"> <x> -0.1 </x> <y> -0.1 </y> <z> -0.15 </z> </location>
      <static_friction> 0.8 </static_friction>
      <dynamic_friction> 0.5 </dynamic_friction>
      <rolling_friction> 0.5 </rolling_friction>
      <spring_coeff unit="N/M"> 800 </spring_coeff>
      <damping_coeff unit="N/M/SEC"> 30 </damping_coeff>
      <max_steer unit="DEG"> 0 </max_steer>
      <brake_group> NONE </brake_group>
      <retractable> 0 </retractable>
    </contact>
    <contact type="BOGEY" name="LEG_FRONT_RIGHT">
      <location unit="M"> <x> -0.1 </x> <y> 0.1 </y> <z> -0.15 </z> </location>
      <static_friction> 0.8 </static_friction>
      <dynamic_friction> 0.5 </dynamic_friction>
      <rolling_friction> 0.5 </rolling_friction>
      <spring_coeff unit="N/M"> 800 </spring_coeff>
      <damping_coeff unit="N/M/SEC"> 30 </damping_coeff>
      <max_steer unit="DEG"> 0 </max_steer>
      <brake_group> NONE </brake_group>
      <retractable> 0 </retractable>
    </contact>
    <contact type="BOGEY" name="LEG_REAR_LEFT">
      <location unit="M"> <x> 0.1 </x> <y> -0.1 </y> <z> -0.15 </z> </location>
      <static_friction> 0.8 </static_friction>
      <dynamic_friction> 0.5 </dynamic_friction>
      <rolling_friction> 0.5 </rolling_friction>
      <spring_coeff unit="N/M"> 800 </spring_coeff>
      <damping_coeff unit="N/M/SEC"> 30 </damping_coeff>
      <max_steer unit="DEG"> 0 </max_steer>
      <brake_group> NONE </brake_group>
      <retractable> 0 </retractable>
    </contact>
    <contact type="BOGEY" name="LEG_REAR_RIGHT">
      <location unit="M"> <x> 0.1 </x> <y> 0.1 </y> <z> -0.15 </z> </location>
      <static_friction> 0.8 </static_friction>
      <dynamic_friction> 0.5 </dynamic_friction>
      <rolling_friction> 0.5 </rolling_friction>
      <spring_coeff unit="N/M"> 800 </spring_coeff>
      <damping_coeff unit="N/M/SEC"> 30 </damping_coeff>
      <max_steer unit="DEG"> 0 </max_steer>
      <brake_group> NONE </brake_group>
      <retractable> 0 </retractable>
    </contact>
    <contact type="STRUCTURE" name="ARM_MOTOR1">
      <location unit="M"> <x> -0.1591 </x> <y> 0.1591 </y> <z> 0.030 </z> </location>
      <static_friction> 0.8 </static_friction> <dynamic_friction> 0.6 </dynamic_friction>
      <spring_coeff unit="N/M"> 2000 </spring_coeff> <damping_coeff unit="N/M/SEC"> 60 </damping_coeff>
    </contact>
    <contact type="STRUCTURE" name="ARM_MOTOR2">
      <location unit="M"> <x> 0.1591 </x> <y> -0.1591 </y> <z> 0.030 </z> </location>
      <static_friction> 0.8 </static_friction> <dynamic_friction> 0.6 </dynamic_friction>
      <spring_coeff unit="N/M"> 2000 </spring_coeff> <damping_coeff unit="N/M/SEC"> 60 </damping_coeff>
    </contact>
    <contact type="STRUCTURE" name="ARM_MOTOR3">
      <location unit="M"> <x> -0.1591 </x> <y> -0.1591 </y> <z> 0.030 </z> </location>
      <static_friction> 0.8 </static_friction> <dynamic_friction> 0.6 </dynamic_friction>
      <spring_coeff unit="N/M"> 2000 </spring_coeff> <damping_coeff unit="N/M/SEC"> 60 </damping_coeff>
    </contact>
    <contact type="STRUCTURE" name="ARM_MOTOR4">
      <location unit="M"> <x> 0.1591 </x> <y> 0.1591 </y> <z> 0.030 </z> </location>
      <static_friction> 0.8 </static_friction> <dynamic_friction> 0.6 </dynamic_friction>
      <spring_coeff unit="N/M"> 2000 </spring_coeff> <damping_coeff unit="N/M/SEC"> 60 </damping_coeff>
    </contact>
    <contact type="STRUCTURE" name="TOP">
      <location unit="M"> <x> 0.0 </x> <y> 0.0 </y> <z> 0.08 </z> </location>
      <static_friction> 0.8 </static_friction> <dynamic_friction> 0.6 </dynamic_friction>
      <spring_coeff unit="N/M"> 2000 </spring_coeff> <damping_coeff unit="N/M/SEC"> 60 </damping_coeff>
    </contact>
  </ground_reactions>

  <propulsion/>

  <system name="imfly_quad_rotors">
    <!-- motor commands, 0..1, PX4 output order -->
    <property value="0.0">fcs/motor-cmd-norm[0]</property>
    <property value="0.0">fcs/motor-cmd-norm[1]</property>
    <property value="0.0">fcs/motor-cmd-norm[2]</property>
    <property value="0.0">fcs/motor-cmd-norm[3]</property>
    <!-- An empty atmosphere/override node, no value under it read: JSBSim's atmosphere (FGAtmosphere::Calculate)
         looks the node up by name among the atmosphere's children every frame until it exists, then keeps it,
         and computes T, p and rho as without it while it has no temperature, pressure or density child (the
         same bits: tests/test_quad_model_folded.py). -->
    <property value="0">atmosphere/override</property>
    <!-- The rotors' thrust and torque are the functions of the external reactions below (named
         rotors/motorN/thrust-lbf and rotors/motorN/torque-lbft; until issue 14's coord14 session they were FCS
         functions here whose properties the forces read: the same values at the same point of the frame).
         The rotor constants are values inside each function, in the equation's order (the products are left
         folds: F_lbf = ((((((C_T*rho)*515.378818)*n_max)*n_max)*D^4)*u)*0.224808943), so JSBSim reads two
         properties a function instead of seven and computes no pow() per frame; D^4 = 0.254^4 =
         0.004162314256 and D^5 = 0.001057227821024 are pow()'s results written out exactly (repr), 2 pi =
         6.283185307179586. The N and N m values are not kept as properties of their own: the conversion to
         lbf / lbf ft is the last factor of the same product, the same bits as the two steps
         (tests/test_quad_model_folded.py flies this model against tests/data/imfly_quad_reference.xml, the
         model before the fold, bit for bit). C_T = 0.1185, C_pow = 0.048, n_max = 108.8 rev/s, D = 0.254 m,
         rho: atmosphere/rho-slugs_ft3 x 515.378818 (kg/m^3). -->

    <channel name="motor1 (front-right, CCW)">
      <pure_gain name="fcs/motor1-cmd-clip">
        <input>fcs/motor-cmd-norm[0]</input>
        <gain> 1.0 </gain>
        <clipto> <min> 0 </min> <max> 1 </max> </clipto>
      </pure_gain>
      <!-- first-order motor lag, tau = 0.03 s (c1 = 1/tau) -->
      <lag_filter name="fcs/motor1-lag">
        <input>fcs/motor1-cmd-clip</input>
        <c1> 33.333 </c1>
        <output>fcs/motor-pos-norm[0]</output>
      </lag_filter>
    </channel>
    <channel name="motor2 (rear-left, CCW)">
      <pure_gain name="fcs/motor2-cmd-clip">
        <input>fcs/motor-cmd-norm[1]</input>
        <gain> 1.0 </gain>
        <clipto> <min> 0 </min> <max> 1 </max> </clipto>
      </pure_gain>
      <!-- first-order motor lag, tau = 0.03 s (c1 = 1/tau) -->
      <lag_filter name="fcs/motor2-lag">
        <input>fcs/motor2-cmd-clip</input>
        <c1> 33.333 </c1>
        <output>fcs/motor-pos-norm[1]</output>
      </lag_filter>
    </channel>
    <channel name="motor3 (front-left, CW)">
      <pure_gain name="fcs/motor3-cmd-clip">
        <input>fcs/motor-cmd-norm[2]</input>
        <gain> 1.0 </gain>
        <clipto> <min> 0 </min> <max> 1 </max> </clipto>
      </pure_gain>
      <!-- first-order motor lag, tau = 0.03 s (c1 = 1/tau) -->
      <lag_filter name="fcs/motor3-lag">
        <input>fcs/motor3-cmd-clip</input>
        <c1> 33.333 </c1>
        <output>fcs/motor-pos-norm[2]</output>
      </lag_filter>
    </channel>
    <channel name="motor4 (rear-right, CW)">
      <pure_gain name="fcs/motor4-cmd-clip">
        <input>fcs/motor-cmd-norm[3]</input>
        <gain> 1.0 </gain>
        <clipto> <min> 0 </min> <max> 1 </max> </clipto>
      </pure_gain>
      <!-- first-order motor lag, tau = 0.03 s (c1 = 1/tau) -->
      <lag_filter name="fcs/motor4-lag">
        <input>fcs/motor4-cmd-clip</input>
        <c1> 33.333 </c1>
        <output>fcs/motor-pos-norm[3]</output>
      </lag_filter>
    </channel>
  </system>

  <!-- inner loops (attitude, rate PID, quad-X mixer; IMFlySim autopilot): Systems/imfly_quad_autopilot.xml -->
  <system file="imfly_quad_autopilot"/>

  <external_reactions>
    <!-- motor1: front-right, spins CCW seen from above -->
    <force name="motor1-thrust" frame="BODY">
      <function name="rotors/motor1/thrust-lbf">
        <product>
          <value>0.1185</value>
          <property>atmosphere/rho-slugs_ft3</property>
          <value>515.378818</value>
          <value>108.8000</value>
          <value>108.8000</value>
          <value>0.004162314256</value>
          <property>fcs/motor-pos-norm[0]</property>
          <value>0.224808943</value>
        </product>
      </function>
      <location unit="M"> <x> -0.1591 </x> <y> 0.1591 </y> <z> 0.030 </z> </location>
      <direction> <x> 0 </x> <y> 0 </y> <z> -1 </z> </direction>
    </force>
    <!-- reaction torque of a CCW rotor on the body: clockwise seen from above = +N (nose right) -->
    <moment name="motor1-torque" frame="BODY">
      <function name="rotors/motor1/torque-lbft">
        <product>
          <quotient>
            <product>
              <value>0.048</value>
              <property>atmosphere/rho-slugs_ft3</property>
              <value>515.378818</value>
              <value>108.8000</value>
              <value>108.8000</value>
              <value>0.001057227821024</value>
              <property>fcs/motor-pos-norm[0]</property>
            </product>
            <value>6.283185307179586</value>
          </quotient>
          <value>0.737562149</value>
        </product>
      </function>
      <direction> <x> 0 </x> <y> 0 </y> <z> 1 </z> </direction>
    </moment>
    <!-- motor2: rear-left, spins CCW seen from above -->
    <force name="motor2-thrust" frame="BODY">
      <function name="rotors/motor2/thrust-lbf">
        <product>
          <value>0.1185</value>
          <property>atmosphere/rho-slugs_ft3</property>
          <value>515.378818</value>
          <value>108.8000</value>
          <value>108.8000</value>
          <value>0.004162314256</value>
          <property>fcs/motor-pos-norm[1]</property>
          <value>0.224808943</value>
        </product>
      </function>
      <location unit="M"> <x> 0.1591 </x> <y> -0.1591 </y> <z> 0.030 </z> </location>
      <direction> <x> 0 </x> <y> 0 </y> <z> -1 </z> </direction>
    </force>
    <!-- reaction torque of a CCW rotor on the body: clockwise seen from above = +N (nose right) -->
    <moment name="motor2-torque" frame="BODY">
      <function name="rotors/motor2/torque-lbft">
        <product>
          <quotient>
            <product>
              <value>0.048</value>
              <property>atmosphere/rho-slugs_ft3</property>
              <value>515.378818</value>
              <value>108.8000</value>
              <value>108.8000</value>
              <value>0.001057227821024</value>
              <property>fcs/motor-pos-norm[1]</property>
            </product>
            <value>6.283185307179586</value>
          </quotient>
          <value>0.737562149</value>
        </product>
      </function>
      <direction> <x> 0 </x> <y> 0 </y> <z> 1 </z> </direction>
    </moment>
    <!-- motor3: front-left, spins CW seen from above -->
    <force name="motor3-thrust" frame="BODY">
      <function name="rotors/motor3/thrust-lbf">
        <product>
          <value>0.1185</value>
          <property>atmosphere/rho-slugs_ft3</property>
          <value>515.378818</value>
          <value>108.8000</value>
          <value>108.8000</value>
          <value>0.004162314256</value>
          <property>fcs/motor-pos-norm[2]</property>
          <value>0.224808943</value>
        </product>
      </function>
      <location unit="M"> <x> -0.1591 </x> <y> -0.1591 </y> <z> 0.030 </z> </location>
      <direction> <x> 0 </x> <y> 0 </y> <z> -1 </z> </direction>
    </force>
    <!-- reaction torque of a CW rotor on the body: counter-clockwise seen from above = -N (nose left) -->
    <moment name="motor3-torque" frame="BODY">
      <function name="rotors/motor3/torque-lbft">
        <product>
          <quotient>
            <product>
              <value>0.048</value>
              <property>atmosphere/rho-slugs_ft3</property>
              <value>515.378818</value>
              <value>108.8000</value>
              <value>108.8000</value>
              <value>0.001057227821024</value>
              <property>fcs/motor-pos-norm[2]</property>
            </product>
            <value>6.283185307179586</value>
          </quotient>
          <value>0.737562149</value>
        </product>
      </function>
      <direction> <x> 0 </x> <y> 0 </y> <z> -1 </z> </direction>
    </moment>
    <!-- motor4: rear-right, spins CW seen from above -->
    <force name="motor4-thrust" frame="BODY">
      <function name="rotors/motor4/thrust-lbf">
        <product>
          <value>0.1185</value>
          <property>atmosphere/rho-slugs_ft3</property>
          <value>515.378818</value>
          <value>108.8000</value>
          <value>108.8000</value>
          <value>0.004162314256</value>
          <property>fcs/motor-pos-norm[3]</property>
          <value>0.224808943</value>
        </product>
      </function>
      <location unit="M"> <x> 0.1591 </x> <y> 0.1591 </y> <z> 0.030 </z> </location>
      <direction> <x> 0 </x> <y> 0 </y> <z> -1 </z> </direction>
    </force>
    <!-- reaction torque of a CW rotor on the body: counter-clockwise seen from above = -N (nose left) -->
    <moment name="motor4-torque" frame="BODY">
      <function name="rotors/motor4/torque-lbft">
        <product>
          <quotient>
            <product>
              <value>0.048</value>
              <property>atmosphere/rho-slugs_ft3</property>
              <value>515.378818</value>
              <value>108.8000</value>
              <value>108.8000</value>
              <value>0.001057227821024</value>
              <property>fcs/motor-pos-norm[3]</property>
            </product>
            <value>6.283185307179586</value>
          </quotient>
          <value>0.737562149</value>
        </product>
      </function>
      <direction> <x> 0 </x> <y> 0 </y> <z> -1 </z> </direction>
    </moment>
  </external_reactions>

  <aerodynamics>
    <!-- body drag: quadratic CdA = 0.04 m^2 (Cd 1.0 on ~0.04 m^2 frontal area) plus linear
         rotor-drag term 0.10 N/(m/s); both along the relative wind -->
    <axis name="DRAG">
      <function name="aero/force/drag_quadratic">
        <product>
          <property>aero/qbar-area</property>
          <value> 1.0 </value>
        </product>
      </function>
      <function name="aero/force/drag_linear">
        <product>
          <property>velocities/vt-fps</property>
          <value> 0.0068522 </value>  <!-- 0.10 N/(m/s) in lbf/(ft/s) -->
        </product>
      </function>
    </axis>
    <!-- angular damping: 0.010 N m s/rad roll/pitch, 0.005 N m s/rad yaw -->
    <axis name="ROLL">
      <function name="aero/moment/roll_damping">
        <product> <property>velocities/p-aero-rad_sec</property> <value> -0.0073756 </value> </product>
      </function>
    </axis>
    <axis name="PITCH">
      <function name="aero/moment/pitch_damping">
        <product> <property>velocities/q-aero-rad_sec</property> <value> -0.0073756 </value> </product>
      </function>
    </axis>
    <axis name="YAW">
      <function name="aero/moment/yaw_damping">
        <product> <property>velocities/r-aero-rad_sec</property> <value> -0.0036878 </value> </product>
      </function>
    </axis>
  </aerodynamics>

</fdm_config>
