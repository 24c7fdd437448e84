# Goal localisation (pipeline/eval/config.py: LocalizeConfig).
top_k: 5
methods: [lagmemo, vlmaps]   # lagmemo = the memory input, named from its attrs
object_template: "{}"        # text encoded for an object goal; {} = its query words (never the category)
# Query settings of each method: only localize (and score) are recomputed when they change; the memory and
# the VLMaps grid are reused. LagMemo: pipeline/memory/config.py QueryConfig; VLMaps: pipeline/baselines/config.py.
lagmemo:
  min_opacity: 0.1         # Gaussians with opacity >= this define an entry's location
  nms_radius: 1.0          # 0 = the paper's plain top-k; conf/tune/lagmemo.yaml: paper + 1 m 30.0 vs paper 28.9 %
  location: mean           # mode: an entry's densest 0.5 m cell (an earlier dev study: a tie, so the default stayed)
  mode_cell_m: 0.5
  autoencoder:             # the memory.quantizer=autoencoder ablation's index
    query_grid: 16
    top_fraction: 0.02
    cluster_cell_m: 0.5
    min_cluster_gaussians: 5
vlmaps:
  mode: labels             # threshold (ours) | labels (VLMaps original) | contrast. labels: the dev-house study
                           # conf/tune/vlmaps.yaml (180 dev goals; benchmarks/results/tune_vlmaps.md) selected the
                           # paper's label-set query (59.4 %) over threshold (58.3) and contrast (51.7)
  vocabulary: [wall, floor, chair, door, table, picture, cabinet, cushion, window, sofa, bed, curtain,
    chest of drawers, plant, sink, stairs, ceiling, toilet, stool, towel, mirror, tv monitor, shower, column,
    bathtub, counter, fireplace, lighting, beam, railing, shelving, blinds, gym equipment, seating, board panel,
    furniture, appliances, clothes, objects, misc]   # VLMaps' mp3dcat list without "void"
  same_label_cos: 0.95     # ours, untuned: a vocabulary word this close to the goal is the goal
  peak_spacing_m: 1.0      # contrast: 1 m peak spacing (the variant first measured); conf/tune/vlmaps.yaml tries 1.5
  smooth_sigma_cells: 0.8
  threshold_margin: 0.05
  threshold_floor: 0.0
  margin_steps: 6
  margin_growth: 1.6
  exclusion_m: 0.5
  closing_iters: 3
  min_component_cells: 4   # the dev-house study (conf/tune/vlmaps.yaml) chose the paper's 4 over 1 (59.4 vs 57.2 %)
  connectivity: 2
# Per goal modality (object / text / image), keys of lagmemo / vlmaps above that a goal of that modality
# is queried with instead (empty = the settings above), e.g. ++localize.by_modality.text.vlmaps.mode=threshold.
# Chosen per modality by the dev-house studies (conf/tune/*.yaml, rule `per_modality_selection`;
# benchmarks/results/tune_*.md): VLMaps queries object goals without the closing (labels-no-closing, 76.7 vs
# 75.0 %) and image goals with the threshold rule at margin 0.10 (61.7 vs 55.0 %); its text goals and every
# LagMemo modality keep the overall choice. The settings pinned are those of the chosen study configuration.
by_modality:
  object: {lagmemo: {}, vlmaps: {mode: labels, closing_iters: 0, min_component_cells: 4}}
  text: {lagmemo: {}, vlmaps: {}}
  image: {lagmemo: {}, vlmaps: {mode: threshold, threshold_margin: 0.10, min_component_cells: 4}}
# candidates.parquet, read by navigation: nav_candidates per method and goal, ground-plane positions at least
# candidate_spacing_m apart whenever the map holds that many (predictions.parquet, which score reads, is unchanged)
nav_candidates: 5
candidate_spacing_m: 1.0
