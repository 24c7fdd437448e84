# Test profile: fewer frames and pixels (same method).
defaults:
  - default
  - _self_
frame_stride: 2
pixel_stride: 2
