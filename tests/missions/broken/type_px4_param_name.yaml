# expect: flight.px4_params.mpc_xy_vel_max: String should match pattern
# a PX4 parameter name PX4 cannot have
name: broken
vehicles:
  list:
  - id: 1
    start: [0, 0]
  - id: 2
    start: [10, 0]
  - id: 3
    start: [20, 0]
formation: {spacing: 10.0, angle: 90deg}
target:
  position: [100, 50]
  approach_angle: 0deg
  reach_radius: 5.0
safety_radius: 1.0
flight:
  px4_params: {mpc_xy_vel_max: 12.0}
