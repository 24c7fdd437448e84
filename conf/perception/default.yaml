# Offline default (procedural scenes): no ground truth between explore and score. The weights-free
# RGB-D `classical` segmenter and the learned `tinyvlm` vision-language model (a small CNN image
# tower trained on TRAIN-split houses against the frozen all-MiniLM-L6-v2 text tower; model card
# and sensor card in docs/perception.md). The earlier ground-truth-fed sensor: perception=sim.
# Not a tuned choice: the default must read no ground truth between explore and score.
# Every key and its meaning: pipeline/perception/config.py.
segmenter: classical
encoder: tinyvlm
frame_stride: 1
seed: 0
