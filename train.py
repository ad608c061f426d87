"""Train a NeRF: ``python train.py [group=option ...] [key=value ...]``; sweeps with ``-m``."""

from __future__ import annotations

import sys
from pathlib import Path

import hydra
from hydra.core.hydra_config import HydraConfig
from hydra.types import RunMode
from omegaconf import DictConfig, OmegaConf

from nerf_lab.training.console import one_console_for_lightning, quiet_libraries
from nerf_lab.training.resolvers import register_resolvers

register_resolvers()
quiet_libraries()  # at import: the DDP processes and a sweep's joblib workers import this file too


@hydra.main(version_base="1.3", config_path="conf", config_name="train")
def main(cfg: DictConfig) -> float | None:
    from nerf_lab.tools.user_errors import exit_on_user_error
    from nerf_lab.training.launchers import share_threads
    from nerf_lab.training.run import launched_rank_zero, resume_config, run_or_record_failure

    hydra_cfg = HydraConfig.get()
    quiet_libraries()  # again here: a joblib worker may run this function without importing the file
    one_console_for_lightning()  # Hydra has set up logging: Lightning's lines through it, once
    with exit_on_user_error():
        share_threads(cfg)  # a job of a parallel sweep takes its share of the cores, not all of them
        if cfg.get("ckpt_path"):
            cfg = resume_config(cfg, list(hydra_cfg.overrides.task))
            if launched_rank_zero():  # a DDP job's other processes share rank 0's run dir and recipe
                OmegaConf.save(cfg, f"{hydra_cfg.runtime.output_dir}/.hydra/config.yaml")
        metrics = run_or_record_failure(cfg, in_multirun=hydra_cfg.mode == RunMode.MULTIRUN)
    # the value a Hydra sweeper optimises
    return None if metrics is None else metrics["quality"]["test"].get("psnr")


def command_line() -> None:
    """What ``python train.py ...`` runs (``sys.argv``): the group choices checked, then Hydra's main."""
    from nerf_lab.tools.user_errors import check_group_choices, check_sweep_values, exit_on_user_error

    with exit_on_user_error():  # loss=l1, seeds=0: one line before Hydra's several-line message
        check_group_choices(sys.argv[1:], Path(__file__).resolve().parent / "conf")
        check_sweep_values(sys.argv[1:])
    main()


if __name__ == "__main__":
    command_line()
