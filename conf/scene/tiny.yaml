# Two-room house at low resolution (80x60) for fast tests.
name: tiny
kind: procedural
seed: 0
n_rooms: 2
area_m2: 30.0
aspect_max: 1.4
wall_objects_per_room: 1
camera:
  resolution_scale: 0.125
goals:
  n_episodes: 3
  subtasks_per_episode: 20
  image_tries: 30
  camera:
    resolution_scale: 0.125
