# Cheap settings for smoke runs of the tuning studies and of `make evaluate` (quick=true): the tiny
# house's size and resolution (conf/scene/tiny.yaml) and every group's fast profile. Not the
# reported quality settings; numbers from quick runs only prove the machinery.
overrides: [scene.n_rooms=2, scene.n_rooms_max=0, scene.area_m2=30.0, scene.aspect_max=1.4,
  scene.wall_objects_per_room=1, scene.camera.resolution_scale=0.125, scene.goals.camera.resolution_scale=0.125,
  scene.goals.image_tries=30, baseline=fast, explore=fast, memory=fast, perception=fast, recon=fast]
