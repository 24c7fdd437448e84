# Training of the tinyvlm image tower (python -m pipeline.perception.train_tinyvlm; make train-sensor).
# Keys: pipeline/perception/config.py TinyVLMTrainConfig. Houses: the first n_houses TRAIN seeds
# (pipeline/world/splits.py); check_seed is a later train seed never trained on.
# Chosen by the sensor ladder on dev houses (conf/perception/ladder.yaml, make sensor-ladder; results
# benchmarks/results/sensor_ladder.md): over the base (40 houses, 32 views, width 24, 6 epochs) it kept
# width 48, 12 epochs with a cosine schedule and early stop, 80 houses and 64 views per house, and (second
# pass, on that schedule) the context crop of the box grown 2x; larger crops, strong augmentation (both
# passes), segmenter masks, more caption templates and 160 houses did not pay where they were tried.
n_houses: 80
views_per_house: 64
goal_views_per_house: 8
crop_size: 24
context: 2.0          # a second, unmasked crop of the box grown 2x (8 input channels)
width: 48
epochs: 12
schedule: cosine
early_stop: 3
batch_instances: 64
batch_views: 4
lr: 0.003
instance_weight: 0.5
unseen_word: object   # unseen-split categories are captioned by this word, never by name
seed: 0
threads: 2
check_seed: 199999
check_views: 8
