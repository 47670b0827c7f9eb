# Local parallel jobs:  pip install ".[cluster]"  (or hydra-joblib-launcher), then
#   python experiments/fit_vs_samples.py -m hydra/launcher=joblib_local model.name=planar,axial ...
# Each job is a process; on a small machine prefer the single-run fast path, which already
# batches every window and restart.  Not needed for CI.
_target_: hydra_plugins.hydra_joblib_launcher.joblib_launcher.JoblibLauncher
n_jobs: 2
backend: null
prefer: processes
require: null
verbose: 0
timeout: null
pre_dispatch: 2*n_jobs
batch_size: auto
temp_folder: null
max_nbytes: null
mmap_mode: r
