# Paper Fig. 5c (Dang & Horn): nine robots from random starts left of the target
# form a row at δ_d = 120° to the leader→target line while the leader flies to the
# target along the approach line β_d = 0. Paper units (Table I) read as metres.
name: paper_fig5c
description: "Fig. 5c: N = 9, row formation at δ_d = 120°, random starts, Table I gains."

vehicles:
  count: 9
  start_region: {x: [0, 200], y: [200, 500], seed: 5, min_spacing: 25.0}

formation: {shape: row, spacing: 60.0, angle: 120deg, lambda: 0.5}
target: {position: [700, 350], approach_angle: 0deg, reach_radius: 25.0}

gains:                      # Table I
  k_target: 9.0
  k_orientation: 0.6
  k_rep1: 80.0
  k_rep2: 12.0
  k_obs1: 90.0
  k_obs2: 15.0
  k_node_hold: 3.0
  k_node_advance: 4.0
  k_node_free: 9.0
  k_damp_node: 1.4
  k_damp_target: 1.4
  k_damp_rep: 1.4
  k_damp_obs: 1.4
  k_rotation: 10.0
  obstacle_range: 25.0

limits: {max_speed: 15.0, max_accel: 50.0}
leader: {trap_window: 15.0, trap_progress: 10.0, trap_min_factor: 2.0}
safety_radius: 10.0
simulation: {duration: 320.0, dt: 0.05, output_interval: 0.1}

# Flown over MAVLink (swarm-ctl fly) the paper's units are metres: the vehicles must be
# allowed the paper's speed and acceleration, so the controller sets these PX4
# parameters on every vehicle before arming (PX4's defaults are 12 m/s and 5 m/s²).
flight:
  altitude: 10.0
  px4_params: {MPC_XY_VEL_MAX: 15.0, MPC_ACC_HOR_MAX: 50.0}
