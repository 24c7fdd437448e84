# The demo house seen by the paper's Stretch camera: 42 deg HFOV at 1.31 m (640x480, square pixels).
defaults:
  - demo
  - _self_
name: demo_stretch
camera:
  hfov_deg: 42.0
  height_m: 1.31
goals:
  camera:
    hfov_deg: 42.0
    height_m: 1.31
