<?xml version="1.0"?>
<!--
  Carbon-Z T-28 propeller: E-flite 14.75 x 10 in two-blade, fixed pitch.
  No measured data for this propeller is published; C_T(J) and C_P(J) are the same
  non-dimensional fit imfly_fw uses (Beard and McLain, "Small Unmanned Aircraft",
  uavbook supplement):
     C_T(J) = 0.09357 - 0.06044 J - 0.1079 J^2
     C_Q(J) = 0.005230 + 0.004970 J - 0.01664 J^2 ,  C_P = 2*pi*C_Q
  whose zero-thrust advance ratio (J ~ 0.69) matches this propeller's geometric pitch
  ratio (10 / 14.75 = 0.68); applied to D = 14.75 in. Beyond J ~ 0.69 the propeller
  windmills (negative thrust and power), which is the drag of the engine-cut glide.
  ixx = 1.2e-3 kg m^2: effective rotor inertia (a ~60 g propeller, 7e-4, plus the
  outrunner's bell; estimate).
-->
<propeller name="carbonz_t28_prop" version="1.1">
  <ixx unit="KG*M2"> 1.2e-3 </ixx>
  <diameter unit="IN"> 14.75 </diameter>
  <numblades> 2 </numblades>
  <constspeed> 0 </constspeed>
  <table name="C_THRUST" type="internal">
    <tableData>
      0.00   0.09357
      0.10   0.08645
      0.20   0.07717
      0.30   0.06573
      0.40   0.05213
      0.50   0.03638
      0.60   0.01846
      0.70  -0.00161
      0.80  -0.02384
      0.90  -0.04823
      1.00  -0.07477
    </tableData>
  </table>
  <table name="C_POWER" type="internal">
    <tableData>
      0.00   0.03286
      0.10   0.03494
      0.20   0.03492
      0.30   0.03282
      0.40   0.02862
      0.50   0.02234
      0.60   0.01396
      0.70   0.00349
      0.80  -0.00907
      0.90  -0.02372
      1.00  -0.04046
    </tableData>
  </table>
</propeller>
