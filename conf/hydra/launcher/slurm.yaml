# One SLURM job per sweep point, submitted as a job array (hydra-submitit-launcher: pip install -e '.[slurm]'):
#   python train.py -m hydra/launcher=slurm hydra.launcher.partition=gpu model=small,fast
# The command returns when every job has ended; each job's sbatch script, stdout/stderr and pickles are in
# <sweep dir>/.submitit/<job id>/, its run dir is <sweep dir>/<job number>/ as with any launcher. The values
# below are the resources of EACH job of the array; they extend the plugin's submitit_slurm config (which
# hydra/launcher=submitit_slurm selects bare: no --cpus-per-task, no --mem, the cluster's defaults).
defaults:
  - submitit_slurm
  - _self_
# --time, minutes: with trainer.max_time leave a margin for the test pass and the renders
timeout_min: 60
# --cpus-per-task: each task's torch threads (threads=auto); with DDP, per task (= per GPU)
cpus_per_task: 8
# --gpus-per-node (null: a CPU job); trainer.accelerator=gpu to use them
gpus_per_node: null
# --ntasks-per-node: 1 for one process per job; for Lightning DDP on N GPUs of a node: N, with
# gpus_per_node=N and trainer.devices=N (Lightning takes its ranks from SLURM and starts no processes)
tasks_per_node: 1
mem_gb: 16             # --mem, per node
nodes: 1               # --nodes (DDP over several nodes: trainer.num_nodes the same)
partition: null        # --partition; null: the cluster's default
account: null          # --account
constraint: null       # --constraint, e.g. a GPU model
gres: null             # --gres, e.g. gpu:a100:1 where the cluster wants it instead of --gpus-per-node
# (more sbatch keys of the plugin: qos, comment, exclude, cpus_per_gpu, gpus_per_task, mem_per_gpu, mem_per_cpu)
# further sbatch options, e.g. {mail-type: END, mail-user: you@lab.org}
additional_parameters: {}
# --array=...%N: at most this many jobs of the array run at once
array_parallelism: 256
# 0: a job that hits its time limit is not requeued (it would train again from step 0; resume a run
# with ckpt_path=<run dir>/checkpoints/last.ckpt instead)
max_num_timeout: 0
# shell lines the sbatch script runs before srun, e.g. ["module load cuda", "source .venv/bin/activate"]
setup: null
