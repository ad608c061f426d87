"""What a figure was measured on: recorded beside every run's cost and printed by the benchmarks, so that
two run dirs from different machines are never compared unawares."""

from __future__ import annotations

import os
import platform
from pathlib import Path

import torch


def cpu_model() -> str:
    """The CPU's model name (``/proc/cpuinfo``), else what ``platform`` knows."""
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or platform.machine()


def machine_info(device: torch.device | str | None = None) -> dict:
    """``cpu`` (model), ``cores`` (the CPUs this process may use), ``threads`` (torch's intra-op threads),
    ``torch`` (version) and ``device`` (``cpu`` or the GPU's name)."""
    device = torch.device(device) if device is not None else torch.device("cpu")
    try:
        cores = len(os.sched_getaffinity(0))
    except AttributeError:  # not on Linux
        cores = os.cpu_count() or 1
    name = torch.cuda.get_device_name(device) if device.type == "cuda" else device.type
    return {"cpu": cpu_model(), "cores": cores, "threads": torch.get_num_threads(), "torch": torch.__version__,
            "device": name}
