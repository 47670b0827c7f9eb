# A Slurm cluster:  pip install ".[cluster]"  (or hydra-submitit-launcher), then
#   python experiments/fit_vs_samples.py -m hydra/launcher=slurm \
#       hydra.launcher.partition=<yours> model.name=point_on_plane,planar 'n_samples=range(5,600,25)'
# One Slurm job per Hydra job; GPU jobs: set gpus_per_node=1 (the batched fit uses it).
# Not named submitit_slurm: that is the plugin's own config, which this one would shadow
# (Hydra then warns of deprecated automatic schema matching).  Every field is the plugin's.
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
