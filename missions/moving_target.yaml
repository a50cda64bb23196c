# Tracking a moving target: five multicopters form a 10 m row behind a ground vehicle
# that drives east at 3 m/s, turns north and stops. The law uses the target's velocity
# (the leader damps its velocity relative to the target's), so the row keeps its
# shape and its approach angle while it follows (docs/control-law.md, "A moving target").
name: moving_target
description: Five drones follow a vehicle driving a timed track at 3 m/s, in a row.

home: {lat: 47.397742, lon: 8.545594, alt: 488.0}

vehicles:
  count: 5
  start_region: {x: [0, 30], y: [0, 30], seed: 7}

formation:
  shape: row
  spacing: 10.0
  angle: 90deg
  lambda: 0.5

target:
  track:                          # waypoints (t seconds from the start of the formation)
    - {t: 0, position: [100, 60]}
    - {t: 35, position: [205, 60]}      # 3 m/s east
    - {t: 38.73, position: [215, 65]}   # a rounded corner, still 3 m/s
    - {t: 42.46, position: [220, 75]}
    - {t: 67.46, position: [220, 150]}  # 3 m/s north, then it stops there
  approach_angle: 0deg
  reach_radius: 10.0

limits:
  max_speed: 8.0
  max_accel: 4.0

flight:
  altitude: 15.0
  hold_time: 20.0                 # s tracking in formation after it is reached
  end_action: land

safety_radius: 2.0

simulation:
  duration: 120.0
  dt: 0.05
