# GOAT-Core scene 00877-4ok3usBNeis (HM3D val): recording under ${paths.goat_core}, real queries under scene.queries_dir.
# Real data uses the real backends (SAM + open_clip); weights from perception.sam.checkpoint / open_clip.
defaults:
  - override /perception@_global_.perception: real
  - _self_

name: 4ok
kind: goat_core
full_id: 00877-4ok3usBNeis
sequence: "0"
queries_dir: ${paths.shared}/goat-core/queries
frame_stride: 1
max_frames: 0
# local_pos.txt quaternion order: auto picks the order under which every camera is upright (the real
# files: w first, Habitat globalpose); wxyz / xyzw force it. Not tuned on houses: a format fact of
# ../shared/goat-core/README.md; 45 deg tolerance admits +-30 deg look actions (docs/world.md).
pose_order: auto
upright_tol_deg: 45.0
camera:
  width: 640
  height: 480
  fx: 388.19
  fy: 388.19
  cx: 319.5
  cy: 239.5
  height_m: 0.88
  resolution_scale: 0.25
