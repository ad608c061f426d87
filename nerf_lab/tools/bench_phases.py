"""Where a training step's time goes, by phase: the encoding's forward and backward, the MLPs' forward and
backward, sampling and packing, rendering (compositing), the optimiser, and the rest (the loss, autograd's own
bookkeeping). For :mod:`nerf_lab.tools.bench`.

One step runs under ``torch.profiler`` with the engine's parts labelled (:func:`labelled_phases`: the encodings'
``forward``, the fields' ``forward``/``forward_packed``/``density``, ``evaluate_field``/``evaluate_packed``/
``OccupancyGrid.kept_along``, ``RaySamplingConfig.composite``/``composite_packed``, ``render_rays``; the optimiser's step is
labelled by torch). Each op's self CPU time goes to the innermost label around it; an op of the backward pass (inside autograd's
``evaluate_function: XBackward``) goes to the backward share of the label around the forward op it differentiates
(linked by the autograd sequence number). The profiler's own overhead weighs more on small ops, so the shares
are of profiled time: they say which phase dominates, not its exact microseconds.
"""

from __future__ import annotations

import contextlib
import functools
from collections.abc import Callable, Iterator

import torch

#: The phases reported, in order.
PHASES = ("encoding forward", "encoding backward", "MLPs forward", "MLPs backward", "sampling/packing", "rendering",
          "optimiser", "other")
_LABEL = "nerf_lab::"
#: label -> (phase of its forward ops, phase of their backward ops); innermost label wins.
_PHASE_OF = {"encoding": ("encoding forward", "encoding backward"), "field": ("MLPs forward", "MLPs backward"),
             "packing": ("sampling/packing", "sampling/packing"), "rendering": ("rendering", "rendering"),
             "sampling": ("sampling/packing", "sampling/packing")}


def _labelled(function: Callable, label: str) -> Callable:
    @functools.wraps(function)
    def wrapper(*args, **kwargs):
        with torch.profiler.record_function(_LABEL + label):
            return function(*args, **kwargs)

    wrapper.__wrapped_phase__ = function
    return wrapper


@contextlib.contextmanager
def labelled_phases() -> Iterator[None]:
    """Within it, the engine's parts run inside ``torch.profiler`` labels (``nerf_lab::encoding``, ``::field``,
    ``::packing``, ``::rendering``, ``::sampling``); outside it, as they were."""
    from nerf_lab.engine import encoding, fields, hashgrid, occupancy, volume_rendering

    targets = [(hashgrid.HashEncoding, "forward", "encoding"), (encoding.FrequencyEncoding, "forward", "encoding"),
               (hashgrid, "spherical_harmonics", "encoding"),
               (volume_rendering, "evaluate_field", "packing"), (volume_rendering, "evaluate_packed", "packing"),
               (occupancy.OccupancyGrid, "kept_along", "packing"), (volume_rendering, "kept_samples", "packing"),
               (volume_rendering.RaySamplingConfig, "composite", "rendering"),
               (volume_rendering.RaySamplingConfig, "composite_packed", "rendering"),
               (volume_rendering, "render_rays", "sampling")]
    for cls in (fields.NeRFField, fields.HashGridField, fields.VoxelGridField):
        targets += [(cls, name, "field") for name in ("forward", "forward_packed", "density") if name in vars(cls)]
    targets = [(owner, name, label) for owner, name, label in targets if hasattr(owner, name)]  # (an older engine)
    saved = [(owner, name, getattr(owner, name)) for owner, name, _ in targets]
    try:
        for owner, name, label in targets:
            setattr(owner, name, _labelled(getattr(owner, name), label))
        yield
    finally:
        for owner, name, original in saved:
            setattr(owner, name, original)


def _innermost_label(event) -> str | None:
    """The innermost ``nerf_lab::`` label around ``event`` (the event itself included), or the optimiser's."""
    while event is not None:
        if event.name.startswith(_LABEL):
            return event.name[len(_LABEL):]
        if event.name.startswith("Optimizer.step#"):
            return "optimiser"
        event = event.cpu_parent
    return None


def _backward_root(event):
    """The ``autograd::engine::evaluate_function: ...`` event ``event`` runs in, or None (a forward op)."""
    while event is not None:
        if event.name.startswith("autograd::engine::evaluate_function"):
            return event
        event = event.cpu_parent
    return None


def phase_shares(step: Callable[[], None]) -> dict[str, float]:
    """Run ``step`` once under the profiler with :func:`labelled_phases`; the share of its profiled CPU time in
    each of :data:`PHASES` (they sum to 1)."""
    from torch.profiler import ProfilerActivity, profile

    with labelled_phases(), profile(activities=[ProfilerActivity.CPU]) as prof:
        step()
    events = list(prof.events())
    forward_ops: dict[int, list] = {}
    for event in events:  # the forward ops by the autograd sequence number they ran at
        if event.sequence_nr >= 0 and _backward_root(event) is None:
            forward_ops.setdefault(event.sequence_nr, []).append(event)
    forward_label: dict[int, str | None] = {}

    def label_of(root) -> str | None:
        """The label around the forward op that ``root`` (``evaluate_function: XBackward0``) differentiates:
        ops that make no autograd node record the current number too, so the op named like the node wins
        (``IndexSelectBackward0`` <- ``aten::index_select``), else the last op at that number."""
        number = root.sequence_nr
        if number not in forward_label:
            node = root.name.rsplit(":", 1)[-1].strip().removeprefix("torch::autograd::")
            stem = node.split("Backward")[0].lower()
            candidates = forward_ops.get(number, [])
            named = [e for e in candidates if e.name.split("::")[-1].replace("_", "") == stem]
            chosen = (named or candidates or [None])[-1]
            forward_label[number] = _innermost_label(chosen) if chosen is not None else None
        return forward_label[number]

    totals = dict.fromkeys(PHASES, 0.0)
    for event in events:
        self_time = event.self_cpu_time_total
        if self_time <= 0:
            continue
        root = _backward_root(event)
        if root is not None:
            label = label_of(root)
            phase = _PHASE_OF[label][1] if label in _PHASE_OF else "other"
        else:
            label = _innermost_label(event)
            phase = "optimiser" if label == "optimiser" else (_PHASE_OF[label][0] if label in _PHASE_OF else "other")
        totals[phase] += self_time
    total = sum(totals.values())
    return {phase: (value / total if total else float("nan")) for phase, value in totals.items()}
