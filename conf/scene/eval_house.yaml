# Evaluation house: the demo house's quality settings (camera, resolution, furniture, goals), with
# size and layout from scene.seed: 5 + seed mod 5 rooms, 28.6 m^2 per room (the demo's 200 m^2 / 7) +-15 %.
# Use test seeds (pipeline/world/splits.py: 1000-1999) only through `make evaluate`; dev seeds
# (0-999) for every choice. Artifacts go to artifacts/house_<seed>/.
defaults:
  - demo
  - _self_
name: house_${.seed}
seed: 0
n_rooms: 5
n_rooms_max: 9
area_per_room_m2: 28.6
area_jitter: 0.15
