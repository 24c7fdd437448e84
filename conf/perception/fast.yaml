# Test profile: the offline default with fewer preview pictures (same masks and features).
segmenter: sim
encoder: sim_vlm
frame_stride: 1
seed: 0
preview:
  n_frames: 2
