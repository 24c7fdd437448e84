# Offline default (procedural scenes): the simulator's instance buffer with the documented
# error model, and the simulated VLM sensor in all-MiniLM-L6-v2 space (docs/perception.md).
# Every key and its meaning: pipeline/perception/config.py.
segmenter: sim
encoder: sim_vlm
frame_stride: 1
seed: 0
