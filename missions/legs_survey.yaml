# A survey row in three legs: five multicopters form a 10 m row, fly it east to A,
# turn the row and fly north to B, then bring it home. Between legs the leader is
# chosen again (the vehicle closest to the next target, the paper's rule) and the
# followers take the new line's nodes by Algorithm 1 while the line turns.
name: legs_survey
description: Five drones fly a row east to A, north to B, and home, holding at each.

home: {lat: 47.397742, lon: 8.545594, alt: 488.0}

vehicles:
  count: 5
  start_region: {x: [0, 30], y: [0, 30], seed: 7}

formation:
  shape: row
  spacing: 10.0
  angle: 90deg                    # δ_d: the row across the direction of travel
  lambda: 0.5

legs:
  - position: [160, 40]           # A
    approach_angle: 0deg          # arrive flying east
    reach_radius: 10.0
    hold_time: 3.0
  - position: [160, 160]          # B: turn the row and fly north
    approach_angle: 90deg
    reach_radius: 10.0
    hold_time: 3.0
  - position: [25, 25]            # home, flown south-west, a centred line this time
    approach_angle: 225deg
    reach_radius: 10.0
    formation: {shape: centred}
    hold_time: 5.0

limits:
  max_speed: 8.0
  max_accel: 4.0

flight:
  altitude: 15.0
  end_action: land

safety_radius: 2.0

simulation:
  duration: 200.0
  dt: 0.05
