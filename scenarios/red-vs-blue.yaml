# Red against blue: each camp flies a quadrotor diamond of 5 towards the other; every node carries
# a weapon cone about its nose (15°, 60 m) and needs the enemy inside it for 1 s to fire (Pk 0.6,
# 4 rounds); a node hit lands and is out. The engagement ends when one camp is left, or at 240 s
# (docs/swarm.md, "Camps and engagements"; GET /api/referee/score).
name: red-vs-blue
description: "Two quadrotor diamonds of 5 meet head on; weapon cones, dwell, Pk, ammunition"
seed: 7
origin: {lat_deg: 32.5680, lon_deg: 116.7850, alt_m: 25.0}
start_time: "2025-06-01T09:30:00Z"
physics: {rate_hz: 120, snapshot_hz: 30}
environment:
  wind: {speed_mps: 2.0, from_deg: 270}
  turbulence: {type: none}
camps:
  - {name: red, color: "#e03c31"}
  - {name: blue, color: "#2f6fdf"}
groups:
  - name: red
    count: 5
    model: imfly_quad
    camp: red
    layout: {type: diamond, spacing_m: 10, center: {north_m: -150, east_m: 0}}
    altitude_m: 30
    heading_deg: 0
    sensors:
      gps: {horizontal_sigma_m: 0.02, vertical_sigma_m: 0.03}
    cameras:
      - {kind: eo}
    formation: {shape: diamond, spacing_m: 10}
    mission:
      formation: false
      items:
        - {command: waypoint, north_m: 150, east_m: 5, alt_m: 30}
        - {command: waypoint, north_m: -150, east_m: 5, alt_m: 30}
        - {command: jump, to: 0, repeat: -1}
  - name: blue
    count: 5
    model: imfly_quad
    camp: blue
    layout: {type: diamond, spacing_m: 10, center: {north_m: 150, east_m: 0}}
    altitude_m: 30
    heading_deg: 180
    sensors:
      gps: {horizontal_sigma_m: 0.02, vertical_sigma_m: 0.03}
    cameras:
      - {kind: eo}
    formation: {shape: line_abreast, spacing_m: 10}
    mission:
      formation: false
      items:
        - {command: waypoint, north_m: -150, east_m: -5, alt_m: 30}
        - {command: waypoint, north_m: 150, east_m: -5, alt_m: 30}
        - {command: jump, to: 0, repeat: -1}
engagement:
  weapon: {half_angle_deg: 15, range_m: 60, dwell_s: 1.0, pk: 0.6, ammunition: 4}
  on_hit: land
  end: last_camp
  time_limit_s: 240
