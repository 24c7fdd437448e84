# Local parallel jobs (joblib). Upstream stages are shared through the artifact cache and its locks.
# Threads: joblib's loky workers get OMP_NUM_THREADS = NUMBA_NUM_THREADS = cores // n_jobs, torch reads it
# and the numba rasteriser uses min(torch.get_num_threads(), NUMBA_NUM_THREADS), so n_jobs jobs side by
# side never oversubscribe the cores. To set it by hand: runtime.torch_threads=<cores / n_jobs>.
defaults:
  - joblib
n_jobs: 2
