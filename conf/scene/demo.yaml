# Default procedural scene: a 7-room single-floor house of about 200 m^2 (GOAT-Core-like),
# GOAT-Core recording camera (640x480, fx = fy = 388.19, 0.88 m high) rendered at 0.25x (160x120).
name: demo
kind: procedural
seed: 0
n_rooms: 7
area_m2: 200.0
aspect_max: 1.6
min_room_m: 2.4
wall_height_m: 2.6
wall_thickness_m: 0.1
door_width_m: 1.0
door_height_m: 2.1
extra_door_prob: 0.35
furniture_density: 1.0
small_objects_max: 3
wall_objects_per_room: 2
windows_per_room: 1
camera:
  width: 640
  height: 480
  fx: 388.19
  fy: 388.19
  cx: 319.5
  cy: 239.5
  hfov_deg: 0.0
  height_m: 0.88
  resolution_scale: 0.25
  depth_min: 0.5
  depth_max: 5.0
  depth_noise_std: 0.0
goals:
  n_episodes: 3
  subtasks_per_episode: 20
  modality_weights: [1.0, 1.0, 1.0]
  image_dist_min_m: 1.0
  image_dist_max_m: 2.5
  camera:
    resolution_scale: 0.25
queries_dir: ${paths.shared}/goat-core/queries
