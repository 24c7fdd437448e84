# Training of the tinyvlm image tower (python -m pipeline.perception.train_tinyvlm; make train-sensor).
# Keys: pipeline/perception/config.py TinyVLMTrainConfig. Houses: the first n_houses TRAIN seeds
# (pipeline/world/splits.py); check_seed is a later train seed never trained on.
# The sizes (40 houses, 24 px crops, width 24, 6 epochs) were fixed a priori to fit the 2-core CPU
# budget, not tuned; the only look at a dev house was a check after training (demo house, seed 0:
# single-view zero-shot top-1 64.5 %, benchmarks/results/sensor_card_dev.json; docs/perception.md).
n_houses: 40
views_per_house: 32
goal_views_per_house: 8
crop_size: 24
width: 24
epochs: 6
batch_instances: 64
batch_views: 4
lr: 0.003
instance_weight: 0.5
unseen_word: object   # unseen-split categories are captioned by this word, never by name
seed: 0
threads: 2
check_seed: 199999
check_views: 8
