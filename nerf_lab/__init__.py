"""nerf_lab: a PyTorch Lightning + Hydra experiment framework for NeRF."""

__version__ = "0.1.0"
