# VLMaps baseline (pipeline/baselines/config.py documents every key; values here mirror the schema).
# Numbers from VLMaps' public builder: 5 cm cells, depth 0.1-6 m, height band up to 1.5 m,
# distance weight exp(-r^2 / (2 * 0.6)), mask closing 3, smoothing sigma 0.8 cells.
cell_m: 0.05
frame_stride: 1
pixel_stride: 1
depth_min_m: 0.1
depth_max_m: 6.0
height_min_m: -0.05
height_max_m: 1.5
obstacle_min_height_m: 0.1
distance_weighting: true
distance_sigma_sq_m2: 0.6
pad_m: 0.5
query:
  mode: labels             # threshold (ours) | labels (VLMaps original) | contrast. labels: selected by the dev-house
                           # study conf/tune/vlmaps.yaml (47.2 vs threshold 45.0 %, 180 dev goals; docs/evaluation.md)
  vocabulary: [wall, floor, chair, door, table, picture, cabinet, cushion, window, sofa, bed, curtain,
    chest of drawers, plant, sink, stairs, ceiling, toilet, stool, towel, mirror, tv monitor, shower, column,
    bathtub, counter, fireplace, lighting, beam, railing, shelving, blinds, gym equipment, seating, board panel,
    furniture, appliances, clothes, objects, misc]   # VLMaps' mp3dcat list without "void"
  same_label_cos: 0.95     # ours, untuned: a vocabulary word this close to the goal is the goal
  peak_spacing_m: 1.0      # contrast: 1 m peak spacing (the variant issue #15 measured); conf/tune/vlmaps.yaml tries 1.5
  smooth_sigma_cells: 0.8
  threshold_margin: 0.05
  threshold_floor: 0.0
  margin_steps: 6
  margin_growth: 1.6
  exclusion_m: 0.5
  closing_iters: 3
  min_component_cells: 4
  connectivity: 2
