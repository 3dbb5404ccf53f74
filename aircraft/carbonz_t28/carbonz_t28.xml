<?xml version="1.0"?>
<!--
  E-flite Carbon-Z T-28 Trojan ("carbonz_t28"), the airframe of CMU AirLab's ALFA
  dataset: 1.98 m span, 0.692 m^2 low wing, 1.60 m long, electric (Power 60 500 Kv
  outrunner, 6S, 14.75 x 10 two-blade propeller), about 5.8 kg as flown with its
  research avionics. Every number and its source: aircraft/README.md ("carbonz_t28").

  Sign conventions (JSBSim native, as imfly_fw and the stock c172x):
    fcs/aileron-cmd-norm  +1 : right roll   (left aileron TE down)
    fcs/elevator-cmd-norm +1 : nose DOWN    (elevator TE down)
    fcs/rudder-cmd-norm   +1 : nose LEFT    (rudder TE left)
  Aerodynamic coefficients are referenced to the CG (AERORP = CG).
  The inner loops are imfly_fw's system file, named relative to this directory (one file, shared).
-->
<fdm_config name="carbonz_t28" version="2.0" release="BETA"
            xmlns:xsi="http://www.w3.org/2001/XMLSchema-instance"
            xsi:noNamespaceSchemaLocation="http://jsbsim.sourceforge.net/JSBSim.xsd">

  <fileheader>
    <author>IMFlySim</author>
    <filecreationdate>2026-12-17</filecreationdate>
    <version>1.0</version>
    <description>E-flite Carbon-Z T-28 (ALFA dataset airframe) for IMFlySim validation</description>
    <reference refID="Horizon" author="Horizon Hobby / E-flite" title="Carbon-Z T-28 specifications (span, length, wing area, weight, power system)" date="2015"/>
    <reference refID="MA2016" author="T. Hamm, R. Ramsey" title="E-flite Carbon-Z T-28 product review, Model Aviation, March 2016" date="2016"/>
    <reference refID="Roskam" author="J. Roskam" title="Airplane Design Part V (non-dimensional radii of gyration)" date="1985"/>
    <reference refID="BeardMcLain2012" author="R. W. Beard, T. W. McLain" title="Small Unmanned Aircraft (propeller fit, uavbook supplement)" date="2012"/>
  </fileheader>

  <!-- Structural frame: X aft from the nose, Y right, Z up. -->
  <metrics>
    <wingarea unit="M2"> 0.692 </wingarea>   <!-- 1073 sq in -->
    <wingspan unit="M"> 1.98 </wingspan>     <!-- 78 in -->
    <chord unit="M"> 0.35 </chord>           <!-- S / b -->
    <htailarea unit="M2"> 0.157 </htailarea> <!-- tail volume 0.55 at 0.85 m arm (estimate) -->
    <htailarm unit="M"> 0.85 </htailarm>
    <vtailarea unit="M2"> 0.070 </vtailarea>
    <vtailarm unit="M"> 0.90 </vtailarm>
    <location name="AERORP" unit="M">
      <x> 0.48 </x> <y> 0.0 </y> <z> 0.0 </z>
    </location>
    <location name="EYEPOINT" unit="M">
      <x> 0.40 </x> <y> 0.0 </y> <z> 0.08 </z>
    </location>
    <location name="VRP" unit="M">
      <x> 0.48 </x> <y> 0.0 </y> <z> 0.0 </z>
    </location>
  </metrics>

  <mass_balance>
    <!-- Roskam's radii of gyration for single-engine propeller aircraft (Rx 0.25, Ry 0.38,
         Rz 0.39): Ixx = m (b Rx / 2)^2, Iyy = m (L Ry / 2)^2, Izz = m ((b + L)/2 Rz / 2)^2 -->
    <ixx unit="KG*M2"> 0.355 </ixx>
    <iyy unit="KG*M2"> 0.536 </iyy>
    <izz unit="KG*M2"> 0.707 </izz>
    <ixz unit="KG*M2"> 0.0 </ixz>
    <emptywt unit="KG"> 5.8 </emptywt>
    <location name="CG" unit="M">
      <x> 0.48 </x> <y> 0.0 </y> <z> 0.0 </z>
    </location>
  </mass_balance>

  <ground_reactions>
    <!-- tricycle gear (the real one retracts; modelled down, without its drag), wheels 0.20 m below the CG -->
    <contact type="BOGEY" name="NOSE_GEAR">
      <location unit="M"> <x> 0.22 </x> <y> 0.0 </y> <z> -0.20 </z> </location>
      <static_friction> 0.8 </static_friction>
      <dynamic_friction> 0.5 </dynamic_friction>
      <rolling_friction> 0.04 </rolling_friction>
      <spring_coeff unit="N/M"> 2500 </spring_coeff>
      <damping_coeff unit="N/M/SEC"> 100 </damping_coeff>
      <max_steer unit="DEG"> 20 </max_steer>
      <brake_group> NONE </brake_group>
      <retractable> 0 </retractable>
    </contact>
    <contact type="BOGEY" name="LEFT_MAIN">
      <location unit="M"> <x> 0.56 </x> <y> -0.25 </y> <z> -0.20 </z> </location>
      <static_friction> 0.8 </static_friction>
      <dynamic_friction> 0.5 </dynamic_friction>
      <rolling_friction> 0.04 </rolling_friction>
      <spring_coeff unit="N/M"> 3500 </spring_coeff>
      <damping_coeff unit="N/M/SEC"> 140 </damping_coeff>
      <max_steer unit="DEG"> 0 </max_steer>
      <brake_group> LEFT </brake_group>
      <retractable> 0 </retractable>
    </contact>
    <contact type="BOGEY" name="RIGHT_MAIN">
      <location unit="M"> <x> 0.56 </x> <y> 0.25 </y> <z> -0.20 </z> </location>
      <static_friction> 0.8 </static_friction>
      <dynamic_friction> 0.5 </dynamic_friction>
      <rolling_friction> 0.04 </rolling_friction>
      <spring_coeff unit="N/M"> 3500 </spring_coeff>
      <damping_coeff unit="N/M/SEC"> 140 </damping_coeff>
      <max_steer unit="DEG"> 0 </max_steer>
      <brake_group> RIGHT </brake_group>
      <retractable> 0 </retractable>
    </contact>
    <!-- structure points: spinner, belly, wing tips, tail cone, fin top -->
    <contact type="STRUCTURE" name="NOSE">
      <location unit="M"> <x> 0.0 </x> <y> 0.0 </y> <z> 0.0 </z> </location>
      <static_friction> 0.8 </static_friction> <dynamic_friction> 0.6 </dynamic_friction>
      <spring_coeff unit="N/M"> 6000 </spring_coeff> <damping_coeff unit="N/M/SEC"> 200 </damping_coeff>
    </contact>
    <contact type="STRUCTURE" name="BELLY">
      <location unit="M"> <x> 0.48 </x> <y> 0.0 </y> <z> -0.10 </z> </location>
      <static_friction> 0.8 </static_friction> <dynamic_friction> 0.6 </dynamic_friction>
      <spring_coeff unit="N/M"> 6000 </spring_coeff> <damping_coeff unit="N/M/SEC"> 200 </damping_coeff>
    </contact>
    <contact type="STRUCTURE" name="LEFT_WING_TIP">
      <location unit="M"> <x> 0.52 </x> <y> -0.99 </y> <z> 0.02 </z> </location>
      <static_friction> 0.8 </static_friction> <dynamic_friction> 0.6 </dynamic_friction>
      <spring_coeff unit="N/M"> 6000 </spring_coeff> <damping_coeff unit="N/M/SEC"> 200 </damping_coeff>
    </contact>
    <contact type="STRUCTURE" name="RIGHT_WING_TIP">
      <location unit="M"> <x> 0.52 </x> <y> 0.99 </y> <z> 0.02 </z> </location>
      <static_friction> 0.8 </static_friction> <dynamic_friction> 0.6 </dynamic_friction>
      <spring_coeff unit="N/M"> 6000 </spring_coeff> <damping_coeff unit="N/M/SEC"> 200 </damping_coeff>
    </contact>
    <contact type="STRUCTURE" name="TAIL">
      <location unit="M"> <x> 1.55 </x> <y> 0.0 </y> <z> 0.0 </z> </location>
      <static_friction> 0.8 </static_friction> <dynamic_friction> 0.6 </dynamic_friction>
      <spring_coeff unit="N/M"> 6000 </spring_coeff> <damping_coeff unit="N/M/SEC"> 200 </damping_coeff>
    </contact>
    <contact type="STRUCTURE" name="FIN_TOP">
      <location unit="M"> <x> 1.50 </x> <y> 0.0 </y> <z> 0.30 </z> </location>
      <static_friction> 0.8 </static_friction> <dynamic_friction> 0.6 </dynamic_friction>
      <spring_coeff unit="N/M"> 6000 </spring_coeff> <damping_coeff unit="N/M/SEC"> 200 </damping_coeff>
    </contact>
  </ground_reactions>

  <propulsion>
    <engine file="carbonz_t28_motor">
      <thruster file="carbonz_t28_prop">
        <location unit="M"> <x> -0.02 </x> <y> 0.0 </y> <z> 0.0 </z> </location>
        <orient unit="DEG"> <roll> 0 </roll> <pitch> 0 </pitch> <yaw> 0 </yaw> </orient>
        <sense> 1 </sense>
        <p_factor> 0.0 </p_factor>
      </thruster>
    </engine>
  </propulsion>

  <!-- inner loops (attitude + rate control; IMFlySim autopilot): imfly_fw's system file -->
  <system file="../imfly_fw/Systems/imfly_fw_autopilot"/>

  <flight_control name="carbonz_t28">

    <!-- validation/elevator-override 1: the elevator follows validation/elevator-cmd-norm (the ALFA replay's
         ArduPlane pitch loop, backend/imflysim/validation/arduplane_pitch.py) instead of fcs/elevator-cmd-norm
         (imfly_fw's loop or a pass-through); 0, the default, is the ordinary airframe -->
    <property value="0">validation/elevator-override</property>
    <property value="0">validation/elevator-cmd-norm</property>
    <!-- the longitudinal coefficients a replay may tune (aircraft/README.md; the values are the estimates) -->
    <property value="-8.4">aero/t28/cmq</property>
    <property value="1.0">aero/t28/cma-scale</property>
    <property value="-0.95">aero/t28/cmde</property>
    <!-- the tail's downwash lag: its Cmq and CLq (-8.4, 3.5) times de/da = 0.4995 (Nelson, Flight Stability and
         Automatic Control, 2nd ed., sections 2.6 and 3.3; aircraft/README.md) -->
    <property value="-4.2">aero/t28/cmadot</property>
    <property value="1.75">aero/t28/cladot</property>
    <!-- the energy balance's corrections (docs/validation.md, fifth ALFA round; aircraft/README.md): added to the
         drag polar's CD0 and induced-drag factor k (CD = CD0 + k CL^2), and a factor on the propeller's thrust.
         The file's values leave the model as estimated; a replay sets the identified ones -->
    <property value="0">aero/t28/cd0-delta</property>
    <property value="0">aero/t28/cdi-delta</property>
    <property value="1">propulsion/t28/thrust-scale</property>

    <channel name="Pitch break at the stall">
      <!-- dCm/dCL of the stall's lift loss (component build-up, Etkin and Reid, Dynamics of Flight, 3rd ed.,
           section 2.3, with this model's numbers): -(x + a_t eta V_H (de/da) / CLa), the CG x = h - h_ac aft
           of the wing's aerodynamic centre following from the static stability the model flies with,
           Cma = CLa x - a_t eta V_H (1 - de/da): x = (0.84975 + Cma) / CLa, Cma = -0.44 aero/t28/cma-scale;
           de/da = 2 CLa / (pi AR) = 0.4995, a_t 3.4237 /rad (Helmbold, tail AR 3.1), eta 0.9, V_H 0.551:
           a_t eta V_H (1 - de/da) = 0.84975, a_t eta V_H (de/da) / CLa = 0.19078 -->
      <fcs_function name="aero/t28/stall-break-per-dcl">
        <function>
          <product>
            <value>-1</value>
            <sum>
              <quotient>
                <difference> <value>0.84975</value> <product> <value>0.44</value> <property>aero/t28/cma-scale</property> </product> </difference>
                <value>4.445</value>
              </quotient>
              <value>0.19078</value>
            </sum>
          </product>
        </function>
      </fcs_function>
    </channel>

    <channel name="Pitch">
      <switch name="fcs/elevator-source-norm">
        <default value="fcs/elevator-cmd-norm"/>
        <test value="validation/elevator-cmd-norm"> validation/elevator-override GT 0.5 </test>
      </switch>
      <summer name="fcs/pitch-trim-sum">
        <input>fcs/elevator-source-norm</input>
        <input>fcs/pitch-trim-cmd-norm</input>
        <clipto> <min> -1 </min> <max> 1 </max> </clipto>
      </summer>
      <aerosurface_scale name="fcs/elevator-control">
        <input>fcs/pitch-trim-sum</input>
        <range> <min> -0.3491 </min> <max> 0.3491 </max> </range>  <!-- +-20 deg -->
        <output>fcs/elevator-pos-rad</output>
      </aerosurface_scale>
      <aerosurface_scale name="fcs/elevator-normalization">
        <input>fcs/elevator-pos-rad</input>
        <domain> <min> -0.3491 </min> <max> 0.3491 </max> </domain>
        <range> <min> -1 </min> <max> 1 </max> </range>
        <output>fcs/elevator-pos-norm</output>
      </aerosurface_scale>
    </channel>

    <channel name="Roll">
      <summer name="fcs/roll-trim-sum">
        <input>fcs/aileron-cmd-norm</input>
        <input>fcs/roll-trim-cmd-norm</input>
        <clipto> <min> -1 </min> <max> 1 </max> </clipto>
      </summer>
      <aerosurface_scale name="fcs/left-aileron-control">
        <input>fcs/roll-trim-sum</input>
        <range> <min> -0.3491 </min> <max> 0.3491 </max> </range>  <!-- +-20 deg -->
        <output>fcs/left-aileron-pos-rad</output>
      </aerosurface_scale>
      <aerosurface_scale name="fcs/right-aileron-control">
        <input>-fcs/roll-trim-sum</input>
        <range> <min> -0.3491 </min> <max> 0.3491 </max> </range>
        <output>fcs/right-aileron-pos-rad</output>
      </aerosurface_scale>
      <aerosurface_scale name="fcs/aileron-normalization">
        <input>fcs/left-aileron-pos-rad</input>
        <domain> <min> -0.3491 </min> <max> 0.3491 </max> </domain>
        <range> <min> -1 </min> <max> 1 </max> </range>
        <output>fcs/aileron-pos-norm</output>
      </aerosurface_scale>
    </channel>

    <channel name="Yaw">
      <summer name="fcs/yaw-trim-sum">
        <input>fcs/rudder-cmd-norm</input>
        <input>fcs/yaw-trim-cmd-norm</input>
        <clipto> <min> -1 </min> <max> 1 </max> </clipto>
      </summer>
      <aerosurface_scale name="fcs/rudder-control">
        <input>fcs/yaw-trim-sum</input>
        <range> <min> -0.4363 </min> <max> 0.4363 </max> </range>  <!-- +-25 deg -->
        <output>fcs/rudder-pos-rad</output>
      </aerosurface_scale>
      <aerosurface_scale name="fcs/rudder-normalization">
        <input>fcs/rudder-pos-rad</input>
        <domain> <min> -0.4363 </min> <max> 0.4363 </max> </domain>
        <range> <min> -1 </min> <max> 1 </max> </range>
        <output>fcs/rudder-pos-norm</output>
      </aerosurface_scale>
      <pure_gain name="fcs/steer-from-rudder">
        <input>fcs/yaw-trim-sum</input>
        <gain> -1.0 </gain>
        <output>fcs/steer-cmd-norm</output>
      </pure_gain>
    </channel>

    <channel name="Throttle">
      <!-- motor/ESC spool-up: first-order lag, tau = 0.1 s (lag = 1/tau) -->
      <actuator name="fcs/throttle-actuator">
        <input>fcs/throttle-cmd-norm[0]</input>
        <lag> 10.0 </lag>
        <clipto> <min> 0 </min> <max> 1 </max> </clipto>
        <output>fcs/throttle-pos-norm[0]</output>
      </actuator>
    </channel>

    <channel name="Propeller reaction torque">
      <!-- as imfly_fw: JSBSim's EnginePower/max(0.01, omega) reaction torque spikes at zero
           rpm (air start); torque and gyroscopic moments disabled, thrust unaffected -->
      <fcs_function name="fcs/propeller-sense-override">
        <function> <value> 0.0 </value> </function>
        <output>propulsion/engine[0]/propeller-sense</output>
      </fcs_function>
    </channel>

  </flight_control>

  <aerodynamics>

    <!-- alpha range searched by the JSBSim trim routine: up to the CLmax angle -->
    <alphalimits unit="DEG">
      <min> -10.0 </min>
      <max> 11.0 </max>
    </alphalimits>

    <function name="aero/aileron-eff-rad">
      <description>effective aileron deflection, (left - right)/2, positive = right roll</description>
      <product>
        <value> 0.5 </value>
        <difference>
          <property>fcs/left-aileron-pos-rad</property>
          <property>fcs/right-aileron-pos-rad</property>
        </difference>
      </product>
    </function>

    <axis name="LIFT">
      <function name="aero/force/Lift_alpha">
        <description>Lift due to alpha: CL0 0.43 (tuned, see README), CLa 4.445 /rad (Helmbold, AR 5.67), CLmax 1.30 at 11.2 deg, stall break</description>
        <product>
          <property>aero/qbar-area</property>
          <table>
            <independentVar lookup="row">aero/alpha-rad</independentVar>
            <tableData>
          -3.1416   0.0000
          -2.6180   0.7800
          -2.3562   0.9000
          -2.0944   0.7800
          -1.5708   0.0000
          -1.0472  -0.7800
          -0.7854  -0.8500
          -0.5236  -0.7200
          -0.3491  -0.7200
          -0.2793  -0.8000
          -0.2443  -0.7200
          -0.2094  -0.5008
          -0.1396  -0.1905
          -0.0698   0.1197
           0.0000   0.4300
           0.0698   0.7403
           0.1396   1.0505
           0.1745   1.2057
           0.1957   1.3000
           0.2269   1.2200
           0.2443   1.1600
           0.2793   1.0000
           0.3491   0.8800
           0.5236   0.8500
           0.7854   0.9000
           1.0472   0.7800
           1.5708   0.0000
           2.0944  -0.7800
           2.3562  -0.9000
           2.6180  -0.7800
           3.1416   0.0000
            </tableData>
          </table>
        </product>
      </function>
      <function name="aero/force/Lift_q">
        <description>Lift due to pitch rate, CLq = 3.5 (tail: 2 a_t V_H eta)</description>
        <product>
          <property>aero/qbar-area</property>
          <property>aero/ci2vel</property>
          <property>velocities/q-aero-rad_sec</property>
          <value> 3.5 </value>
        </product>
      </function>
      <function name="aero/force/Lift_alphadot">
        <description>Downwash lag, CLadot = aero/t28/cladot, 1.75 (CLq of the tail x de/da)</description>
        <product>
          <property>aero/qbar-area</property>
          <property>aero/ci2vel</property>
          <property>aero/alphadot-rad_sec</property>
          <property>aero/t28/cladot</property>
        </product>
      </function>
      <function name="aero/force/Lift_elevator">
        <description>Lift due to elevator, CLde = 0.39 /rad (a_t S_h/S tau eta)</description>
        <product>
          <property>aero/qbar-area</property>
          <property>fcs/elevator-pos-rad</property>
          <value> 0.39 </value>
        </product>
      </function>
    </axis>

    <axis name="DRAG">
      <function name="aero/force/Drag_alpha">
        <description>Drag vs alpha: CD0 0.040 + CL^2/(pi e AR), e 0.75, AR 5.67; flat plate post stall</description>
        <product>
          <property>aero/qbar-area</property>
          <table>
            <independentVar lookup="row">aero/alpha-rad</independentVar>
            <tableData>
          -3.1416   0.0600
          -2.6180   0.5000
          -2.3562   0.9000
          -2.0944   1.1200
          -1.5708   1.2800
          -1.0472   1.1200
          -0.7854   0.9000
          -0.5236   0.5000
          -0.3491   0.2600
          -0.2793   0.1500
          -0.2094   0.0588
          -0.1396   0.0427
          -0.0698   0.0411
           0.0000   0.0538
           0.0698   0.0810
           0.1396   0.1226
           0.1745   0.1488
           0.1957   0.1665
           0.2443   0.2000
           0.2793   0.2400
           0.3491   0.3200
           0.5236   0.5500
           0.7854   0.9000
           1.0472   1.1200
           1.5708   1.2800
           2.0944   1.1200
           2.3562   0.9000
           2.6180   0.5000
           3.1416   0.0600
            </tableData>
          </table>
        </product>
      </function>
      <function name="aero/force/Drag_polar_correction">
        <description>The energy balance's correction of the polar: aero/t28/cd0-delta + aero/t28/cdi-delta x CL^2
          (0 with the file's values)</description>
        <product>
          <property>aero/qbar-area</property>
          <sum>
            <property>aero/t28/cd0-delta</property>
            <product> <property>aero/t28/cdi-delta</property> <property>aero/cl-squared</property> </product>
          </sum>
        </product>
      </function>
      <function name="aero/force/Drag_beta">
        <description>Drag due to sideslip, 0.3 beta^2 (estimate)</description>
        <product>
          <property>aero/qbar-area</property>
          <property>aero/beta-rad</property>
          <property>aero/beta-rad</property>
          <value> 0.3 </value>
        </product>
      </function>
      <function name="aero/force/Drag_elevator">
        <description>Drag due to elevator deflection, 0.03 /rad (abs, estimate)</description>
        <product>
          <property>aero/qbar-area</property>
          <abs><property>fcs/elevator-pos-rad</property></abs>
          <value> 0.03 </value>
        </product>
      </function>
    </axis>

    <axis name="SIDE">
      <function name="aero/force/Side_beta">
        <description>Side force due to beta, CYb = -0.35 (estimate: fuselage + fin)</description>
        <product>
          <property>aero/qbar-area</property>
          <property>aero/beta-rad</property>
          <value> -0.35 </value>
        </product>
      </function>
      <function name="aero/force/Side_rudder">
        <description>Side force due to rudder, CYdr = 0.12 (estimate)</description>
        <product>
          <property>aero/qbar-area</property>
          <property>fcs/rudder-pos-rad</property>
          <value> 0.12 </value>
        </product>
      </function>
    </axis>

    <axis name="ROLL">
      <function name="aero/moment/Roll_beta">
        <description>Roll due to beta (dihedral effect), Clb = -0.05 (low wing with dihedral, estimate)</description>
        <product>
          <property>aero/qbar-area</property>
          <property>metrics/bw-ft</property>
          <property>aero/beta-rad</property>
          <value> -0.05 </value>
        </product>
      </function>
      <function name="aero/moment/Roll_p">
        <description>Roll damping, Clp = -0.55 (strip theory, taper 0.5, AR 5.67)</description>
        <product>
          <property>aero/qbar-area</property>
          <property>metrics/bw-ft</property>
          <property>aero/bi2vel</property>
          <property>velocities/p-aero-rad_sec</property>
          <value> -0.55 </value>
        </product>
      </function>
      <function name="aero/moment/Roll_r">
        <description>Roll due to yaw rate, Clr = CL/4 = 0.12 at cruise (estimate)</description>
        <product>
          <property>aero/qbar-area</property>
          <property>metrics/bw-ft</property>
          <property>aero/bi2vel</property>
          <property>velocities/r-aero-rad_sec</property>
          <value> 0.12 </value>
        </product>
      </function>
      <function name="aero/moment/Roll_aileron">
        <description>Roll due to aileron, Clda = 0.20 (outboard 45 % of the semispan, tau 0.45, estimate)</description>
        <product>
          <property>aero/qbar-area</property>
          <property>metrics/bw-ft</property>
          <property>aero/aileron-eff-rad</property>
          <value> 0.20 </value>
        </product>
      </function>
      <function name="aero/moment/Roll_rudder">
        <description>Roll due to rudder, Cldr = 0.005 (estimate)</description>
        <product>
          <property>aero/qbar-area</property>
          <property>metrics/bw-ft</property>
          <property>fcs/rudder-pos-rad</property>
          <value> 0.005 </value>
        </product>
      </function>
    </axis>

    <axis name="PITCH">
      <function name="aero/moment/Pitch_zero">
        <description>Pitch moment at zero alpha, Cm0 = 0.015 (trims near neutral elevator at cruise)</description>
        <product>
          <property>aero/qbar-area</property>
          <property>metrics/cbarw-ft</property>
          <value> 0.015 </value>
        </product>
      </function>
      <function name="aero/moment/Pitch_alpha">
        <description>Static stability, Cma = -0.44 /rad (10 % static margin), saturating beyond 30 deg; x aero/t28/cma-scale (1)</description>
        <product>
          <property>aero/qbar-area</property>
          <property>metrics/cbarw-ft</property>
          <property>aero/t28/cma-scale</property>
          <table>
            <independentVar lookup="row">aero/alpha-rad</independentVar>
            <tableData>
              -3.1416   0.0
              -1.5708   0.35
              -0.5236   0.230
               0.0000   0.0
               0.5236  -0.230
               1.5708  -0.35
               3.1416   0.0
            </tableData>
          </table>
        </product>
      </function>
      <function name="aero/moment/Pitch_stall_break">
        <description>Pitch break at the stall: the linear Cm(alpha) above holds while the lift is linear; when the
          wing stalls its lift falls short of the linear CL by dCL = CL0 + CLa alpha - CL(alpha) (tabulated from
          the CL table to +-30 deg, faded to 0 at +-90 deg, beyond the build-up's reach), which takes away the
          wing's own moment about the CG and its downwash at the tail: dCm = aero/t28/stall-break-per-dcl x dCL
          (the Pitch channel above; -0.283 with the file's Cma)</description>
        <product>
          <property>aero/qbar-area</property>
          <property>metrics/cbarw-ft</property>
          <property>aero/t28/stall-break-per-dcl</property>
          <table>
            <independentVar lookup="row">aero/alpha-rad</independentVar>
            <tableData>
              -1.5708   0.0
              -0.5236  -1.1774
              -0.3491  -0.4017
              -0.2793  -0.0115
              -0.2443   0.0
               0.1957   0.0
               0.2094   0.0959
               0.2269   0.2186
               0.2443   0.3559
               0.2793   0.6715
               0.3142   0.8866
               0.3491   1.1017
               0.4363   1.5043
               0.5236   1.9074
               1.5708   0.0
            </tableData>
          </table>
        </product>
      </function>
      <function name="aero/moment/Pitch_q">
        <description>Pitch damping, Cmq = aero/t28/cmq, -8.4 (tail: -2 a_t V_H (l_t/c) eta)</description>
        <product>
          <property>aero/qbar-area</property>
          <property>metrics/cbarw-ft</property>
          <property>aero/ci2vel</property>
          <property>velocities/q-aero-rad_sec</property>
          <property>aero/t28/cmq</property>
        </product>
      </function>
      <function name="aero/moment/Pitch_alphadot">
        <description>Downwash lag, Cmadot = aero/t28/cmadot, -4.2 (Cmq of the tail x de/da)</description>
        <product>
          <property>aero/qbar-area</property>
          <property>metrics/cbarw-ft</property>
          <property>aero/ci2vel</property>
          <property>aero/alphadot-rad_sec</property>
          <property>aero/t28/cmadot</property>
        </product>
      </function>
      <function name="aero/moment/Pitch_elevator">
        <description>Pitch due to elevator, Cmde = aero/t28/cmde, -0.95 /rad (-a_t V_H tau eta)</description>
        <product>
          <property>aero/qbar-area</property>
          <property>metrics/cbarw-ft</property>
          <property>fcs/elevator-pos-rad</property>
          <property>aero/t28/cmde</property>
        </product>
      </function>
    </axis>

    <axis name="YAW">
      <function name="aero/moment/Yaw_beta">
        <description>Weathercock stability, Cnb = 0.06 (estimate)</description>
        <product>
          <property>aero/qbar-area</property>
          <property>metrics/bw-ft</property>
          <property>aero/beta-rad</property>
          <value> 0.06 </value>
        </product>
      </function>
      <function name="aero/moment/Yaw_p">
        <description>Yaw due to roll rate, Cnp = -CL/8 = -0.03 at cruise (estimate)</description>
        <product>
          <property>aero/qbar-area</property>
          <property>metrics/bw-ft</property>
          <property>aero/bi2vel</property>
          <property>velocities/p-aero-rad_sec</property>
          <value> -0.03 </value>
        </product>
      </function>
      <function name="aero/moment/Yaw_r">
        <description>Yaw damping, Cnr = -0.10 (estimate)</description>
        <product>
          <property>aero/qbar-area</property>
          <property>metrics/bw-ft</property>
          <property>aero/bi2vel</property>
          <property>velocities/r-aero-rad_sec</property>
          <value> -0.10 </value>
        </product>
      </function>
      <function name="aero/moment/Yaw_aileron">
        <description>Adverse yaw, Cnda = -0.01 (estimate)</description>
        <product>
          <property>aero/qbar-area</property>
          <property>metrics/bw-ft</property>
          <property>aero/aileron-eff-rad</property>
          <value> -0.01 </value>
        </product>
      </function>
      <function name="aero/moment/Yaw_rudder">
        <description>Yaw due to rudder, Cndr = -0.06 (positive rudder = TE left = nose left; estimate)</description>
        <product>
          <property>aero/qbar-area</property>
          <property>metrics/bw-ft</property>
          <property>fcs/rudder-pos-rad</property>
          <value> -0.06 </value>
        </product>
      </function>
    </axis>

  </aerodynamics>

  <external_reactions>
    <!-- the energy balance's thrust correction: (propulsion/t28/thrust-scale - 1) x the propeller's thrust, along
         its thrust line (body x, through the CG's height): the thrust becomes thrust-scale x the propeller's at
         the same shaft power and airspeed (0 with the file's scale 1) -->
    <force name="thrust-correction" frame="BODY">
      <function>
        <product>
          <difference> <property>propulsion/t28/thrust-scale</property> <value>1</value> </difference>
          <property>propulsion/engine/thrust-lbs</property>
        </product>
      </function>
      <location unit="M"> <x> -0.02 </x> <y> 0.0 </y> <z> 0.0 </z> </location>
      <direction> <x> 1 </x> <y> 0 </y> <z> 0 </z> </direction>
    </force>
  </external_reactions>

</fdm_config>
