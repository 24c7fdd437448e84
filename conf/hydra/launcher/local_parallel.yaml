# Local parallel jobs (joblib). Upstream stages are shared through the artifact cache and its locks.
defaults:
  - joblib
n_jobs: 2
