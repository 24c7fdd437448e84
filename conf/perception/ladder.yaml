# The sensor ladder (python -m pipeline.perception.ladder; make sensor-ladder; module doc). Written before
# any rung ran. Rungs are cumulative: each trains the configuration kept so far plus its overrides.
# Measured on the dev houses of the localisation tuning studies (conf/tune/lagmemo.yaml), never on test houses.
scene: eval_house
houses: [2, 3, 4]
card_stride: 2            # every 2nd explore frame's ground-truth masks (as the test-house card)
perceive: true            # time the demo house's perceive stage with each rung's weights
reference: true          # also measure the shipped weights as they are (a row that is not a rung)
# The base rung: the training configuration the ladder started from (the sensor shipped before it), pinned
# here so the ladder means the same after its outcome became the default.
base: [n_houses=40, views_per_house=32, width=24, epochs=6, schedule=onecycle, early_stop=0, context=0.0]
overrides: []             # Hydra overrides of the dev houses (none)
rule:
  text: >-
    objective = mean of single-view top-1, synonym-split top-1 by the goal's word, image-goal top-1 and
    100 x mean per-frame verifier AUC (all on dev houses); a rung is kept when its objective is at least
    min_gain points above the last kept rung's and its training (<= 3 h on 2 cores) and the demo house's
    perceive (<= 60 s) fit the budget; the chosen configuration is the last kept rung
  min_gain: 1.0
  budget: {train_s: 10800, perceive_s: 60}
# Order: the changes that leave the amount of data alone first, the ones that multiply every later rung's
# training time (epochs, houses, views) last.
rungs:
  - {name: base, overrides: []}
  - {name: crop32, overrides: [crop_size=32]}
  - {name: crop48, overrides: [crop_size=48]}
  - {name: crop64, overrides: [crop_size=64], requires: crop48}
  - {name: width32, overrides: [width=32]}
  - {name: width48, overrides: [width=48]}
  - {name: context, overrides: [context=2.0]}
  - {name: augment, overrides: [augment=strong]}
  - {name: segmenter-masks, overrides: [mask_source=both]}
  - name: paraphrases
    overrides: ['templates=["{category}","a photo of a {colour} {category}","a {material} {category}","the {colour} {material} {category}","a {category} in the {room}","{colour} {category}","a {category} made of {material}","an image of the {material} {category}","the {category} of a {room}"]']
  - {name: epochs-cosine, overrides: [epochs=12, schedule=cosine, early_stop=3]}
  - {name: houses80, overrides: [n_houses=80]}
  - {name: houses160, overrides: [n_houses=160], requires: houses80}
  - {name: views64, overrides: [views_per_house=64]}
  # Second pass, added after the first pass had run (same rule): in it every change that does not add data
  # (crop, width, context, augmentation, segmenter masks, captions) was tried at 6 epochs on 40 houses, where
  # the tower is under-trained; the ones that regularise or add inputs are tried again on the longer schedule.
  - {name: context-2, overrides: [context=2.0]}
  - {name: augment-2, overrides: [augment=strong]}
  # epochs24 (about 2x the training) before segmenter-masks-2 (about 4x the samples): the cheaper of the two
  # pending rungs first; neither had run when they were reordered
  - {name: epochs24, overrides: [epochs=24]}
  - {name: segmenter-masks-2, overrides: [mask_source=both]}
not_run:
  - "perception at 2x frame resolution: explore renders one resolution for perceive and reconstruction; a 320x240 sensor path is not built"
