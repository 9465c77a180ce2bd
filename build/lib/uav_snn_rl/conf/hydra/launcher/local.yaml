# Local sweeps: Hydra's joblib launcher (one process per job), 2 jobs at a time.
# More or fewer at once: hydra.launcher.n_jobs=N (keep N x runtime.threads <= the machine's cores).
defaults:
  - joblib

n_jobs: 2
