"""The NeRF radiance field: an MLP mapping (position, view direction) to (rgb, density)."""

from __future__ import annotations

from collections.abc import Sequence

import torch
import torch.nn.functional as F
from torch import Tensor, nn

from nerf_lab.encoding import FrequencyEncoding
from nerf_lab.fused import linear_relu


def _at_least_float32(x: Tensor) -> Tensor:
    """bf16 MLP outputs back to float32 for the heads' activations; float64 stays float64."""
    return x.to(torch.promote_types(x.dtype, torch.float32))


class NeRFField(nn.Module):
    """The MLP of Mildenhall et al. (2020), fig. 7, with the layout taken from the constructor.

    ``depth`` ReLU layers of ``width`` units; the encoded position is fed again at each layer in ``skips``
    (as a second matmul into that layer rather than a concatenation, which is the same function without
    the copy). Density is a linear head on the last trunk layer. With ``use_viewdirs`` the colour comes
    from a ``width``-wide feature layer and the encoded direction through one ``width // 2`` ReLU layer;
    the direction's part of that layer is computed once per ray and broadcast over the ray's samples.
    Without it, colour is a linear head on the trunk. With ``fuse_linear_relu`` each trunk layer without a
    skip runs its matmul, bias and ReLU as one oneDNN kernel on the CPU (``nerf_lab.fused``; the same function).
    """

    def __init__(
        self,
        depth: int = 8,
        width: int = 256,
        skips: Sequence[int] = (4,),
        pos_freqs: int = 10,
        dir_freqs: int = 4,
        use_viewdirs: bool = True,
        density_activation: str = "relu",
        density_bias: float = 0.0,
        fuse_linear_relu: bool = True,
    ) -> None:
        super().__init__()
        if depth < 1 or width < 1:
            raise ValueError(f"depth and width must be >= 1, got depth={depth}, width={width}")
        if any(not 0 < s < depth for s in skips):
            raise ValueError(f"skips must lie in 1..{depth - 1}, got {list(skips)}")
        if density_activation not in ("relu", "softplus"):
            raise ValueError(f"density_activation must be 'relu' or 'softplus', got {density_activation!r}")
        self.skips = frozenset(skips)
        self.use_viewdirs = use_viewdirs
        self.density_activation = density_activation
        self.fuse_linear_relu = fuse_linear_relu
        self.position_encoding = FrequencyEncoding(3, pos_freqs)
        self.direction_encoding = FrequencyEncoding(3, dir_freqs)
        pos_dim = self.position_encoding.out_dim
        self.trunk = nn.ModuleList(
            [nn.Linear(pos_dim, width)] + [nn.Linear(width, width) for _ in range(depth - 1)]
        )
        self.skip_inputs = nn.ModuleDict({str(s): nn.Linear(pos_dim, width, bias=False) for s in sorted(self.skips)})
        self.density_head = nn.Linear(width, 1)
        nn.init.constant_(self.density_head.bias, density_bias)
        if use_viewdirs:
            self.feature = nn.Linear(width, width)
            self.view_feature = nn.Linear(width, width // 2)
            self.view_direction = nn.Linear(self.direction_encoding.out_dim, width // 2, bias=False)
            self.rgb_head = nn.Linear(width // 2, 3)
        else:
            self.rgb_head = nn.Linear(width, 3)

    def _trunk(self, positions: Tensor) -> Tensor:
        """(N, 3) positions -> (N, width) last trunk features.

        Runs on 2-D (samples, features) matrices: a linear layer on a 3-D input returns a view of its 2-D
        result, and an in-place ReLU on that view makes autograd copy and zero-fill the whole gradient
        (``CopySlices``) in backward; on 2-D matrices the in-place ReLU is free.
        """
        encoded = self.position_encoding(positions)
        h = encoded
        for i, layer in enumerate(self.trunk):
            if i in self.skips:
                h = F.relu(layer(h) + self.skip_inputs[str(i)](encoded), inplace=True)
            else:
                h = linear_relu(h, layer, fused=self.fuse_linear_relu)
        return h

    def _density(self, h: Tensor) -> Tensor:
        raw = _at_least_float32(self.density_head(h).squeeze(-1))
        return F.relu(raw) if self.density_activation == "relu" else F.softplus(raw)

    def density(self, positions: Tensor) -> Tensor:
        """Density only (no colour head), as a hierarchical sampler needs at test time.

        Args:
            positions: (n_rays, n_samples, 3).

        Returns:
            sigma: (n_rays, n_samples), float32, >= 0.
        """
        return self._density(self._trunk(positions.reshape(-1, 3))).reshape(positions.shape[:-1])

    def forward(self, positions: Tensor, directions: Tensor) -> tuple[Tensor, Tensor]:
        """Evaluate the field at every sample of every ray.

        Args:
            positions: (n_rays, n_samples, 3).
            directions: (n_rays, 3) unit view directions, one per ray.

        Returns:
            rgb: (n_rays, n_samples, 3) in [0, 1]; sigma: (n_rays, n_samples), >= 0; float32 (float64 for a float64 field).
        """
        assert positions.ndim == 3 and positions.shape[-1] == 3, f"positions: expected (R, S, 3), got {tuple(positions.shape)}"
        assert directions.shape == (positions.shape[0], 3), f"directions: expected ({positions.shape[0]}, 3), got {tuple(directions.shape)}"
        n_rays, n_samples = positions.shape[:2]
        h = self._trunk(positions.reshape(-1, 3))  # (R*S, W)
        sigma = self._density(h).reshape(n_rays, n_samples)
        if self.use_viewdirs:
            view = self.view_direction(self.direction_encoding(directions))  # (R, W/2), once per ray
            h = self.view_feature(self.feature(h)).reshape(n_rays, n_samples, -1) + view[:, None, :]
            h = F.relu(h, inplace=True).reshape(n_rays * n_samples, -1)
        rgb = torch.sigmoid(_at_least_float32(self.rgb_head(h))).reshape(n_rays, n_samples, 3)
        return rgb, sigma
