# The paper's formation experiment with fixed wings: 14 imfly_fw fly a diamond, then change to a
# diagonal (echelon right) at 80 s and re-form. The leader (wing-1) flies a box mission; the
# followers run the formation follower (airspeed, course and altitude within their turn and speed
# limits) on beacons the data link delivers. RTK-grade GPS, as in the quadrotor experiment.
name: formation-diamond-fixedwing
description: "14 fixed wings: diamond, then diagonal (echelon right) at 80 s"
seed: 16
origin: {lat_deg: 32.5680, lon_deg: 116.7850, alt_m: 25.0}
start_time: "2025-06-01T09:30:00Z"
physics: {rate_hz: 120, snapshot_hz: 30}
environment:
  wind: {speed_mps: 3.0, from_deg: 270}
  turbulence: {type: none}
camps:
  - {name: red, color: "#e03c31"}
groups:
  - name: wing
    count: 14
    model: imfly_fw
    camp: red
    layout: {type: diamond, spacing_m: 30}
    altitude_m: 120
    heading_deg: 0
    sensors:
      gps: {horizontal_sigma_m: 0.02, vertical_sigma_m: 0.03}
    formation:
      shape: diamond
      spacing_m: 30
      control: leader_follower
      changes:
        - {at_s: 80, shape: echelon_right}
    mission:
      formation: false
      items:
        - {command: waypoint, north_m: 1500, east_m: 0, alt_m: 120}
        - {command: waypoint, north_m: 1500, east_m: 1000, alt_m: 120}
        - {command: waypoint, north_m: 0, east_m: 1000, alt_m: 120}
        - {command: waypoint, north_m: 0, east_m: 0, alt_m: 120}
        - {command: jump, to: 0, repeat: -1}
