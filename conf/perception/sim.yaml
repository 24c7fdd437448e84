# Ablation only, ground-truth-fed: the simulator's instance buffer with the documented error model
# (`sim`) and the simulated VLM sensor (`sim_vlm`, features computed from the true instances under
# each mask). Overstates what multi-view fusion buys; docs/perception.md.
segmenter: sim
encoder: sim_vlm
frame_stride: 1
seed: 0
