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
# query settings (mode, vocabulary, smoothing, ...): conf/localize/default.yaml `vlmaps:` (querying never
# rebuilds the grid)
