# Frontier exploration with the paper's action space (forward 0.25 m, turn 30 deg, look 30 deg,
# base radius 0.17 m) on a 5 cm grid; FMM shortest paths (scikit-fmm).
max_steps: 1500
forward_m: 0.25
turn_deg: 30.0
look_deg: 30.0
base_radius_m: 0.17
cell_m: 0.05
obstacle_min_m: 0.1
obstacle_max_m: 1.5
floor_tol_m: 0.06
ray_stride: 2
min_frontier_cells: 8
goal_reached_m: 0.4
replan_every: 4
fallback_radius_frac: 0.0
initial_spin: true
spin_at_goal: false
odometry_drift_m: 0.0
odometry_drift_deg: 0.0
seed: 0
