# Ablation: LangSplat-style autoencoder latent instead of the two-level codebook.
# Use as `memory=autoencoder` (a profile) or `memory.quantizer=autoencoder` (same thing).
defaults:
  - default
  - _self_
quantizer: autoencoder
