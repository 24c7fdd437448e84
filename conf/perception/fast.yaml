# Test profile: the offline default (classical + tinyvlm) with fewer preview pictures (same masks and features).
segmenter: classical
encoder: tinyvlm
frame_stride: 1
seed: 0
preview:
  n_frames: 2
