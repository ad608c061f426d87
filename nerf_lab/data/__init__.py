"""Datasets: the Blender-format reader and the built-in scene simulator."""
