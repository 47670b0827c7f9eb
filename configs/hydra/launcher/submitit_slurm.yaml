# A Slurm cluster:  pip install hydra-submitit-launcher  (or ".[cluster]"), then
#   python experiments/fit_vs_samples.py -m hydra/launcher=submitit_slurm \
#       hydra.launcher.partition=<yours> model=point_on_plane,planar 'n_samples=range(5,600,25)'
# One Slurm job per Hydra job; GPU jobs: set gpus_per_node=1 (the batched fit uses it).
_target_: hydra_plugins.hydra_submitit_launcher.submitit_launcher.SlurmLauncher
submitit_folder: ${hydra.sweep.dir}/.submitit/%j
timeout_min: 60
cpus_per_task: 4
gpus_per_node: null
tasks_per_node: 1
mem_gb: 16
nodes: 1
name: ${hydra.job.name}
stderr_to_stdout: false
partition: null
qos: null
comment: null
constraint: null
exclude: null
gres: null
cpus_per_gpu: null
gpus_per_task: null
mem_per_gpu: null
mem_per_cpu: null
account: null
signal_delay_s: 120
max_num_timeout: 0
additional_parameters: {}
array_parallelism: 256
setup: null
