# Paper Fig. 8 / 7b (Dang & Horn): the leader flies along the approach line β_d = 0 into
# a U-shaped obstacle (60 deep, 100 wide, open toward the swarm). It is trapped: the
# detector (less than 10 m of progress toward the target in 15 s, farther than 2·r^τ)
# hands the lead to the robot then closest to the target; the old leader becomes a
# free robot, escapes the U along its walls (rotational field) and rejoins.
name: paper_fig8
description: "Fig. 8 / 7b: the leader is trapped in a U obstacle; leader change, old leader rejoins."

vehicles:
  count: 9
  start_region: {x: [0, 200], y: [200, 500], seed: 5, min_spacing: 25.0}

formation: {shape: row, spacing: 60.0, angle: 90deg, lambda: 0.5}
target: {position: [700, 350], approach_angle: 0deg, reach_radius: 25.0}
obstacles:
  - polyline: {points: [[400, 300], [460, 300], [460, 400], [400, 400]]}   # the U, open west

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
