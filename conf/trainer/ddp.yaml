# Multi-process data-parallel training (DDP): python train.py trainer=ddp [trainer.devices=N]
# The default trainer plus Lightning's DDP strategy: one process per device (GPUs: NCCL; CPU: gloo, chosen
# by Lightning from the accelerator). Lightning starts the other processes itself by re-running train.py
# with this job's overrides in this job's run dir (nerf_lab.training.run.ddp_child_command; also in a multirun).
#
# data.batch_size stays the rays of one optimiser step, across all processes: each of the W processes trains
# its own batch_size / W of every step's batch (batch_size must divide by W), DDP averages their gradients,
# and the update is the one-process update: keep model.lr as it is. The test views are shared out among the
# processes too; rank 0 gathers the records and writes metrics.json, whose cost is the whole job's
# (cost.world_size, rays_trained summed over ranks, per-rank peaks in cost.ranks). Not under DDP:
# data.batch_mode=patches, distillation novel rays, and the collapse guard's restarts (it warns and records).
#
# On a cluster that starts one process per device itself (srun, torchrun), give every process the same
# hydra.run.dir.
defaults:
  - default
  - _self_

strategy: ddp
devices: 2
# the ray batches are split among the processes by nerf_lab.data.datamodule (rank_share), not by a
# DistributedSampler
use_distributed_sampler: false
