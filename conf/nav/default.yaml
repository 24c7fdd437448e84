# Memory-guided multi-goal navigation (pipeline/nav/config.py: NavConfig). nav.method=all runs every
# method in `compare`; nav.method=<name> one of `methods`. The verify thresholds and image mode come from
# the dev-house calibration study (`make calibrate-verify`, benchmarks/results/verify_calibration.md).
method: all
compare: [lagmemo, vlmaps, frontier, lagmemo_noverify, oracle_goal, oracle_candidates]
# verify: false = every candidate passes (drive to the first reachable one, face it, STOP).
methods:
  lagmemo: {candidates: lagmemo, verify: true}            # memory top-5 + on-site verification
  vlmaps: {candidates: vlmaps, verify: true}              # VLMaps top-5, same agent and verification
  frontier: {candidates: none, verify: true}              # CoWs-like: no memory, frontier search + verification
  lagmemo_noverify: {candidates: lagmemo, verify: false}  # Table V(b): stop at the first candidate
  # Two ceilings (read ground truth: the goal's true instance positions), ordered by ground-plane distance
  # from the subtask's start position:
  oracle_goal: {candidates: oracle_goal, verify: false}   # the nearest true instance, verification always passes: the planner's ceiling
  oracle_candidates: {candidates: oracle_candidates, verify: true}   # every true instance, this verifier decides: the verifier's ceiling
max_steps: 200       # per subtask: STOP within it, or the budget is spent (a forced stop: fails under every rule but lenient)
start_seed: 0        # episode start poses: seeded random navigable poses from (start_seed, scene.seed, episode), every method alike
top_k: 5
approach_m: 0.5
approach_max_m: 1.5
scan_m: 1.2
scan_turns: 12
scan_decision: first   # first passing scan frame (stop there) | best-scoring passing frame of the whole scan
stop_near_m: 0.6
frontier_verify_every: 1
frontier_reached_m: 0.4
revisit_m: 1.5
max_episodes: 0
max_subtasks: 0
workers: 0           # processes over (method, episode) runs; 0 = runtime.workers; results do not depend on it
map:
  ray_stride: 2
  collision_width_m: 0.2
  unknown_traversable: true
  plan_margin_m: 0.0      # clearance beyond the base radius: 0.0 chosen by `make tune-nav ARGS=study=planner` over 0.05 and 0.10 (dev mean SR 13.3 vs 11.7 vs 9.4)
  relaxed_radius_frac: 0.5
  forget_collisions: false  # no path left even relaxed: drop the collision marks and plan again; kept off by `make tune-nav ARGS=study=unstick` (dev mean SR 18.7 vs 17.9)
planner:
  ring_min_cells: 4.0
  ring_max_cells: 5.0
  turn_tol_deg: 20.0       # chosen by `make tune-nav ARGS=study=follow` over 15 and the 0.5 / 1.0 m lookaheads (dev mean SR 19.6 vs 18.7 / 17.9 / 17.5)
  lookahead_m: 0.0        # 0: the ring's best cell; > 0: the farthest descent-path cell in straight sight this close
  reach_m: 0.2
  replan_lookahead_m: 3.0
  crop_margin_m: 3.0
  stuck_collisions: 3
  recovery_turn_deg: 90.0
# On-site verification (pipeline/nav/config.py VerifyConfig). rule: the dev navigation study
# conf/tune/nav/onsite.yaml chose frame over hypothesis and hypothesis + budget return (mean SR over four
# methods 17.5 vs 16.2 vs 14.6 %; benchmarks/results/tune_nav_onsite.md). rule=hypothesis: object hypotheses at the
# candidate; gate_m through image_query, accept, memory_weight and floor_margin are the choices of the
# dev-house study `make study-verify` (houses 2-4, the first 30 goals of each, both memories' candidate
# lists, its selection rule in pipeline/nav/onsite_study.py; benchmarks/results/onsite_study.md).
# rule=frame: the best mask of a 12-turn scan (with frame_gate, of the masks at the candidate); text_threshold,
# image_threshold and frame_gate are the dev navigation study's choice conf/tune/nav/verify.yaml (per-frame-gated:
# mean SR 18.3 against 16.1 for the earlier thresholds ungated; benchmarks/results/tune_nav_verify.md), its
# thresholds the per-frame balanced-accuracy optimum of the calibration (python -m pipeline.nav.calibrate,
# object + text pooled); image_mode embedding over ORB by per-frame AUC 0.86 vs 0.56.
verify:
  rule: frame
  gate_m: 1.2
  occlusion_tol_m: 0.5
  edge_margin_px: 4.0
  view_m: 2.5
  look_turns: 1
  reposition_m: 1.5
  object_radius_m: 0.3
  distractors: [wall, floor, chair, door, table, picture, cabinet, cushion, window, sofa, bed, curtain,
    chest of drawers, plant, sink, stairs, ceiling, toilet, stool, towel, mirror, tv monitor, shower, column,
    bathtub, counter, fireplace, lighting, beam, railing, shelving, blinds, gym equipment, seating, board panel,
    furniture, appliances, clothes, objects, misc]   # VLMaps' mp3dcat list without "void"
  same_label_cos: 0.7
  image_query: mean
  pick: best
  fusion: mean
  distractor_weight: {object: 1.0, text: 1.0, image: 0.0}
  accept: {object: 0.0941, text: 0.0615, image: 0.8901}
  memory_weight: 0.5
  floor_margin: 0.1
  frontier_min_views: 2
  budget_return: false      # hypothesis rule: walk back to the best object seen when the steps left only cover that
  return_path_factor: 1.3   # steps per forward step of the distance back, plus the margin (a priori, untuned)
  return_margin_steps: 8
  frame_gate: true          # frame rule at a candidate: only masks within gate_m of it count, the stop goes to that object
  # frame_return kept off by `make tune-nav ARGS=study=return` (dev mean SR 18.3 for off, margin 0.05 and 1.0 alike: a tie)
  frame_return: false       # no gated scan passed: go back to the best-scoring scanned candidate before frontier search ...
  frame_floor_margin: 0.05  # ... when its best gated mask lies this close (cosine) below the threshold (a priori)
  # the memory's rank in the frame rule: candidate k's threshold rises by (k - 1) x this (cosine; 0 = off);
  # kept off by `make tune-nav ARGS=study=memory` (dev mean SR 18.7 for off and 0.25 sd per rank, 18.3 for 0.5 sd)
  frame_rank_step: {object: 0.0, text: 0.0, image: 0.0}
  text_threshold: 0.148
  min_mask_frac: 0.004
  max_depth_m: 3.5
  image_mode: embedding
  image_threshold: 0.56
  orb_features: 500
  orb_upscale: 4.0
  orb_patch: 15
  orb_ratio: 0.75
  orb_min_inliers: 12
  ransac_px: 4.0
# Scoring (score_nav; docs/navigation.md "Scoring"): primary = STOP within success_m geodesic of the target's
# footprint; strict (GOAT-Bench) = STOP within success_strict_m of a view point; lenient (the earlier rule) =
# any stop, forced ones too, within success_lenient_m of a view point. SPL uses the primary success.
success_m: 1.0
success_strict_m: 0.25
success_lenient_m: 1.0
view_radius_m: 1.0
view_samples: 9
indexing_m: 1.5
plot_subtasks: 3
# The verifier's dev-house calibration study (python -m pipeline.nav.calibrate; not part of any stage key).
calibrate:
  pos_frames: 3
  neg_instances: 3
  room_frames: 1
  dist_min_m: 0.9
  dist_max_m: 1.6
  min_visible_frac: 0.004
  max_target_frac: 0.0
  tries: 24
  max_goals: 0
  seed: 0
