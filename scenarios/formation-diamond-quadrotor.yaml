# The paper's formation experiment with quadrotors: 14 nodes fly a diamond (rows 1, 2, 3, 4, 3, 1),
# then change to a diagonal (echelon right) at 40 s and re-form. The leader (diamond-1) flies a
# racetrack mission; the 13 followers run the formation follower on their companion computers
# and know the others only through the state beacons the data link delivers (docs/swarm.md).
# The GPS is RTK-grade (u-blox ZED-F9P class, 0.01 m + 1 ppm CEP): with the default single-point
# GPS (2.1 m per axis, independent per node) the relative error between two nodes alone is ~4 m
# (docs/swarm.md, "In the running simulation").
name: formation-diamond-quadrotor
description: "14 quadrotors: diamond, then diagonal (echelon right) at 40 s"
seed: 16
origin: {lat_deg: 32.5680, lon_deg: 116.7850, alt_m: 25.0}
start_time: "2025-06-01T09:30:00Z"
physics: {rate_hz: 120, snapshot_hz: 30}
environment:
  wind: {speed_mps: 2.0, from_deg: 270}
  turbulence: {type: none}
camps:
  - {name: red, color: "#e03c31"}
groups:
  - name: diamond
    count: 14
    model: imfly_quad
    camp: red
    layout: {type: diamond, spacing_m: 10}
    altitude_m: 30
    heading_deg: 0
    sensors:
      gps: {horizontal_sigma_m: 0.02, vertical_sigma_m: 0.03}
    formation:
      shape: diamond
      spacing_m: 10
      control: leader_follower
      changes:
        - {at_s: 40, shape: echelon_right}
    mission:
      formation: false   # the leader flies the waypoints; the followers fly their slots
      items:
        - {command: waypoint, north_m: 200, east_m: 0, alt_m: 30}
        - {command: waypoint, north_m: 200, east_m: 150, alt_m: 30}
        - {command: waypoint, north_m: 0, east_m: 150, alt_m: 30}
        - {command: waypoint, north_m: 0, east_m: 0, alt_m: 30}
        - {command: jump, to: 0, repeat: -1}
