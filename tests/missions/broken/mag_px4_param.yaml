# expect: flight.px4_params: MPC_XY_VEL_MAX = 1e+300 does not fit a PX4 parameter (float32
# a PX4 parameter no float32 holds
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
  px4_params: {MPC_XY_VEL_MAX: 1.0e+300}
