"""A field forced into the empty-scene collapse, for the collapse guard's tests: its density is zero, so
every ray renders the background whatever it is trained on."""

from __future__ import annotations

from torch import Tensor

from nerf_lab.engine.fields import NeRFField


class ZeroDensityField(NeRFField):
    """A NeRFField whose density is multiplied by 0 (so it stays in the graph, with zero gradient)."""

    def _density(self, h: Tensor) -> Tensor:
        return super()._density(h) * 0.0


class EmptyAtFirstField(NeRFField):
    """A NeRFField whose density is zero for its first ``empty_calls`` training forward passes (a run that
    collapses and then comes back)."""

    empty_calls, training_calls = 12, 0

    def _density(self, h: Tensor) -> Tensor:
        self.training_calls += int(self.training)
        return super()._density(h) * (0.0 if self.training_calls <= self.empty_calls else 1.0)
