"""What identifies a run's training data: a fingerprint recorded in its config and metrics.json, so that a
later run (a distillation student) can tell whether it trains on the same scene."""

from __future__ import annotations

import hashlib
import logging
from typing import Any, Mapping

import numpy as np
import torch

from nerf_lab.data.blender import ViewSet

log = logging.getLogger(__name__)


def _digest(array: np.ndarray) -> str:
    return hashlib.sha256(np.ascontiguousarray(array).tobytes()).hexdigest()[:16]


def data_fingerprint(train: ViewSet, scene_hash: str | None = None) -> dict[str, Any]:
    """The fingerprint of a training split.

    Returns ``{"poses": digest of the (n, 4, 4) camera-to-world matrices rounded to 1e-5, "views": n,
    "image_size": [H, W], "pixels": digest of the images quantised to 8 bits (None for a split without
    images), "scene_hash": the simulator spec's hash (None for real data)}``."""
    poses = np.round(train.poses.double().numpy(), 5) + 0.0  # + 0.0: -0.0 and 0.0 digest alike
    pixels = None
    if train.images is not None:  # the digest of the (n, H, W, 3) uint8 stack, quantised one view at a time
        digest = hashlib.sha256()
        for image in train.images:
            digest.update(np.ascontiguousarray((image.clamp(0, 1) * 255).round().to(torch.uint8).numpy()).tobytes())
        pixels = digest.hexdigest()[:16]
    return {"poses": _digest(poses), "views": int(train.poses.shape[0]), "image_size": [train.height, train.width],
            "pixels": pixels, "scene_hash": scene_hash[:16] if scene_hash else None}


def fingerprint_difference(teacher: Mapping[str, Any], student: Mapping[str, Any]) -> str | None:
    """Why two fingerprints are not the same scene, or None when they are. The cameras must match; the
    pixels are compared when both runs worked at one image size (a teacher trained at another resolution
    of the same scene is the same scene)."""
    if teacher.get("poses") != student.get("poses") or teacher.get("views") != student.get("views"):
        return (f"the training cameras differ ({teacher.get('views')} views, poses {teacher.get('poses')} "
                f"against {student.get('views')} views, poses {student.get('poses')})")
    if teacher.get("scene_hash") and student.get("scene_hash") and teacher["scene_hash"] != student["scene_hash"]:
        return f"the simulated scenes differ (spec hash {teacher['scene_hash']} against {student['scene_hash']})"
    if list(teacher.get("image_size") or []) == list(student.get("image_size") or []):
        if teacher.get("pixels") != student.get("pixels"):
            return f"the training images differ (pixels {teacher.get('pixels')} against {student.get('pixels')})"
    return None
