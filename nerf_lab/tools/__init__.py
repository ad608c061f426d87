"""The command lines beside ``train.py``: ``python -m nerf_lab.tools.render`` (a trained run along a camera
path), ``simulate`` (write a scene), ``report`` (run dirs -> tables and plots), the benchmarks, and the
one-line reporting of user errors."""
