# The default scenario (`make run`): 14 nodes, mixed fixed-wing and quadrotor, red vs blue.
# After the paper's formation experiment: fixed wings in diamond and diagonal (echelon)
# formation; each camp also has a quadrotor group. Every group arms and flies its
# mission (a patrol box, for ever) from the start; in the wing groups only the leader flies it,
# and the followers hold their slots through the swarm layer (the formation follower on their
# companion computers, on the beacons the data link delivers: docs/swarm.md). Site: Shou County, Huainan.
# The data link is on (docs/datalink.md): a Wi-Fi mesh between the UAVs (a channel per
# camp) and each camp's ground station with a SiK pair per vehicle under every MAVLink
# link (GCS port, console, offboard). `datalink: null` switches it off (every link ideal).
name: default
description: "14 nodes in two camps: fixed-wing diamond and echelon formations, quadrotor groups"
seed: 42
origin: {lat_deg: 32.5680, lon_deg: 116.7850, alt_m: 25.0}
start_time: "2025-06-01T09:30:00Z"
physics: {rate_hz: 120, snapshot_hz: 30}
environment:
  wind: {speed_mps: 3.0, from_deg: 270}
  turbulence: {type: none}
camps:
  - {name: red, color: "#e03c31"}
  - {name: blue, color: "#2f6fdf"}
groups:
  - name: red-wing
    count: 5
    model: imfly_fw
    camp: red
    layout: {type: diamond, spacing_m: 40, center: {north_m: -300, east_m: -500}}
    altitude_m: 120
    heading_deg: 90
    formation: {shape: diamond, spacing_m: 40}
    mission:   # a patrol box flown for ever by the leader (red-wing-1); the others fly their slots
      formation: false
      items:
        - {command: waypoint, north_m: -300, east_m: 300, alt_m: 120}
        - {command: waypoint, north_m: -700, east_m: 300, alt_m: 120}
        - {command: waypoint, north_m: -700, east_m: -500, alt_m: 120}
        - {command: waypoint, north_m: -300, east_m: -500, alt_m: 120}
        - {command: jump, to: 0, repeat: -1}
  - name: red-quad
    count: 2
    model: imfly_quad
    camp: red
    layout: {type: line, spacing_m: 15, center: {north_m: -80, east_m: -60}}
    altitude_m: 30
    heading_deg: 90
    cameras:   # GET /api/nodes/red-quad-1/camera?kind=eo|ir (docs/camera.md)
      - {kind: eo, mount: {gimbal_pitch_deg: 10}}
      - {kind: ir, mount: {gimbal_pitch_deg: 10}}
    mission:
      items:
        - {command: waypoint, north_m: -80, east_m: -20, alt_m: 30}
        - {command: waypoint, north_m: -120, east_m: -20, alt_m: 30}
        - {command: waypoint, north_m: -120, east_m: -60, alt_m: 30}
        - {command: waypoint, north_m: -80, east_m: -60, alt_m: 30}
        - {command: jump, to: 0, repeat: -1}
  - name: blue-wing
    count: 5
    model: imfly_fw
    camp: blue
    layout: {type: echelon, spacing_m: 40, center: {north_m: 300, east_m: 500}}
    altitude_m: 150
    heading_deg: 270
    formation: {shape: echelon_right, spacing_m: 40}
    mission:
      formation: false
      items:
        - {command: waypoint, north_m: 300, east_m: -300, alt_m: 150}
        - {command: waypoint, north_m: 700, east_m: -300, alt_m: 150}
        - {command: waypoint, north_m: 700, east_m: 500, alt_m: 150}
        - {command: waypoint, north_m: 300, east_m: 500, alt_m: 150}
        - {command: jump, to: 0, repeat: -1}
  - name: blue-quad
    count: 2
    model: imfly_quad
    camp: blue
    layout: {type: line, spacing_m: 15, center: {north_m: 80, east_m: 60}}
    altitude_m: 30
    heading_deg: 270
    mission:
      items:
        - {command: waypoint, north_m: 80, east_m: 20, alt_m: 30}
        - {command: waypoint, north_m: 120, east_m: 20, alt_m: 30}
        - {command: waypoint, north_m: 120, east_m: 60, alt_m: 30}
        - {command: waypoint, north_m: 80, east_m: 60, alt_m: 30}
        - {command: jump, to: 0, repeat: -1}
datalink:
  inter_uav:
    radio: {preset: wifi_mesh_2g4}
    channels: per_camp
  ground_link:
    # an IP radio on 2.4 GHz (Wi-Fi OFDM, 6 Mbps): room for PX4's GCS streams, the console's and an
    # offboard client's 50-100 Hz onboard streams on every vehicle at once (a SiK pair, even at its
    # 250 kbps, fills up under an offboard client: PX4 then slows every stream). Range: the stations
    # sit in the middle of the patrol areas, every node within 1.2 km.
    radio: {preset: wifi_mesh_2g4, tx_power_dbm: 30}   # 1 W, as long-range IP radios (Microhard pMDDL class)
    # over open farmland with masts a few metres up: log-distance (n = 2) and 3 dB of shadowing; the
    # default two-ray model's ground-reflection nulls would lose a few % of the big datagrams at 2.4 GHz
    propagation: {model: log_distance, exponent: 2.0, shadowing_sigma_db: 3}
  ground_stations:   # both near the middle of the patrol areas (every node is within 1.2 km)
    - name: red-gcs
      position: {north_m: -150, east_m: -150}
      antenna_height_m: 5
      radio: {preset: wifi_mesh_2g4, tx_power_dbm: 30, antenna: {gain_dbi: 6.0}}
      camps: [red]
    - name: blue-gcs
      position: {north_m: 150, east_m: 150}
      antenna_height_m: 5
      radio: {preset: wifi_mesh_2g4, tx_power_dbm: 30, antenna: {gain_dbi: 6.0}}
      camps: [blue]
