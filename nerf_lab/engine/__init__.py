"""The engine: pure tensor math with shapes in docstrings (cameras, encodings, fields, the hash and voxel
grids, the occupancy grid, sampling, volume rendering, losses, metrics, LPIPS) and the NeRF model that
assembles them (:class:`nerf_lab.engine.model.NeRFModel`). It imports nothing from ``data``, ``training`` or
``tools``."""
