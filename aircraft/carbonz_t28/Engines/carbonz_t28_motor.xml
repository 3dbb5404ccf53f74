<?xml version="1.0"?>
<!--
  Carbon-Z T-28 motor: E-flite Power 60 500 Kv brushless outrunner on 6S (22.2 V).
  JSBSim electric_engine: shaft power = throttle-pos-norm[0] x max power.
  1000 W maximum shaft power: estimate, the motor's ~60 A burst current on 6S (1330 W
  electrical) times ~75 % motor and ESC efficiency; the 14.75 x 10 propeller's static
  power at the motor's loaded speed (~9000 rpm) is about the same (aircraft/README.md).
-->
<electric_engine name="carbonz_t28_motor">
  <power unit="WATTS"> 1000.0 </power>
</electric_engine>
