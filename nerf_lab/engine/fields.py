"""The NeRF radiance field: an MLP mapping (position, view direction) to (rgb, density)."""

from __future__ import annotations

from collections.abc import Sequence

import torch
import torch.nn.functional as F
from torch import Tensor, nn

from nerf_lab.engine.encoding import FrequencyEncoding
from nerf_lab.errors import UserInputError
from nerf_lab.engine.fused import linear_relu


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
    skip runs its matmul, bias and ReLU as one oneDNN kernel on the CPU (``nerf_lab.engine.fused``; the same function).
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
            raise UserInputError(f"depth and width must be >= 1, got depth={depth}, width={width}")
        if any(not 0 < s < depth for s in skips):
            raise UserInputError(f"skips must lie in 1..{depth - 1}, got {list(skips)}")
        if density_activation not in ("relu", "softplus"):
            raise UserInputError(f"density_activation must be 'relu' or 'softplus', got {density_activation!r}")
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

    def forward_packed(self, points: Tensor, directions: Tensor, ray_index: Tensor) -> tuple[Tensor, Tensor]:
        """The field at samples packed from many rays (what an occupancy grid keeps).

        Args:
            points: (N, 3); directions: (R, 3) unit, one per ray; ray_index: (N,) long, each point's ray.

        Returns:
            rgb: (N, 3) in [0, 1]; sigma: (N,), >= 0.
        """
        assert points.ndim == 2 and ray_index.shape == points.shape[:1], (
            f"points (N, 3) and ray_index (N,) expected, got {tuple(points.shape)}, {tuple(ray_index.shape)}")
        h = self._trunk(points)
        sigma = self._density(h)
        if self.use_viewdirs:
            view = self.view_direction(self.direction_encoding(directions))  # (R, W/2), once per ray
            h = F.relu(self.view_feature(self.feature(h)) + view.index_select(0, ray_index), inplace=True)  # see HashGridField
        return torch.sigmoid(_at_least_float32(self.rgb_head(h))), sigma


class _TruncatedExp(torch.autograd.Function):
    """exp(x) whose gradient uses exp(min(x, 15)): Instant-NGP's density activation, without the overflow
    of a large raw density's gradient."""

    @staticmethod
    def forward(ctx, x: Tensor) -> Tensor:
        ctx.save_for_backward(x)
        return torch.exp(x)

    @staticmethod
    def backward(ctx, grad: Tensor) -> Tensor:
        (x,) = ctx.saved_tensors
        return grad * torch.exp(x.clamp(max=15.0))


def truncated_exp(x: Tensor) -> Tensor:
    """exp(x) with the gradient of exp(min(x, 15)). x: any shape -> same shape."""
    return _TruncatedExp.apply(x)


def every_sample(field: nn.Module, positions: Tensor, directions: Tensor) -> tuple[Tensor, Tensor]:
    """A packed field's ``forward_packed`` at every sample of every ray: positions (R, S, 3), directions
    (R, 3) -> rgb (R, S, 3), sigma (R, S)."""
    assert positions.ndim == 3 and positions.shape[-1] == 3, f"positions: expected (R, S, 3), got {tuple(positions.shape)}"
    n_rays, n_samples = positions.shape[:2]
    ray_index = torch.arange(n_rays, device=positions.device).repeat_interleave(n_samples)
    rgb, sigma = field.forward_packed(positions.reshape(-1, 3), directions, ray_index)
    return rgb.reshape(n_rays, n_samples, 3), sigma.reshape(n_rays, n_samples)


class HashGridField(nn.Module):
    """Instant-NGP's NeRF (Müller et al. 2022, §5.4): a multiresolution hash encoding of the position
    (``nerf_lab.engine.hashgrid``) into a one-hidden-layer density MLP whose first output is the log-density and
    whose other ``geo_features`` outputs, with the degree-4 spherical harmonics of the view direction, feed
    the colour MLP (``color_layers`` hidden ReLU layers of ``color_width``).

    Positions are normalised to [0, 1]³ over the box ``aabb`` (x_min, y_min, z_min, x_max, y_max, z_max);
    outside it the density is 0 (the scene is declared inside). The direction's part of the colour MLP's
    first layer is computed once per ray. With ``compile`` (true, false, or ``auto``: where a C++ compiler is
    found) the encoding runs through ``torch.compile`` (``nerf_lab.engine.hashgrid.compiled_hash_encode``; the
    first calls pay ~12 s of compiling, less from Inductor's cache; where compiling fails it warns and runs eagerly).
    """

    def __init__(
        self,
        aabb: Sequence[float] = (-1.5, -1.5, -1.5, 1.5, 1.5, 1.5),
        n_levels: int = 16,
        n_features: int = 2,
        log2_table_size: int = 19,
        base_resolution: int = 16,
        max_resolution: int = 2048,
        width: int = 64,
        geo_features: int = 15,
        color_layers: int = 2,
        color_width: int = 64,
        use_viewdirs: bool = True,
        density_bias: float = 0.0,
        method: str = "index_select",
        compile: bool | str = False,
        fuse_linear_relu: bool = True,
    ) -> None:
        super().__init__()
        from nerf_lab.engine.hashgrid import HashEncoding
        from nerf_lab.engine.occupancy import checked_box

        aabb = checked_box(aabb)
        if width < 1 or geo_features < 0 or color_layers < 1 or color_width < 1:
            raise UserInputError(f"need width, color_width, color_layers >= 1 and geo_features >= 0, got {width}, "
                                 f"{color_width}, {color_layers}, {geo_features}")
        self.register_buffer("aabb", torch.tensor(aabb, dtype=torch.float32), persistent=False)
        self.encoding = HashEncoding(n_levels, n_features, log2_table_size, base_resolution, max_resolution, method,
                                     compile=compile)
        self.use_viewdirs, self.fuse_linear_relu = use_viewdirs, fuse_linear_relu
        self.geo_features = geo_features
        self.density_hidden = nn.Linear(self.encoding.out_dim, width)
        self.density_out = nn.Linear(width, 1 + geo_features)
        nn.init.constant_(self.density_out.bias[:1], density_bias)
        self.color_geo = nn.Linear(geo_features, color_width) if geo_features else None
        self.color_dir = nn.Linear(16, color_width, bias=self.color_geo is None) if use_viewdirs else None
        if self.color_geo is None and self.color_dir is None:
            raise UserInputError("HashGridField: with geo_features=0 the colour needs use_viewdirs")
        self.color_hidden = nn.ModuleList([nn.Linear(color_width, color_width) for _ in range(color_layers - 1)])
        self.rgb_head = nn.Linear(color_width, 3)

    def _geometry(self, points: Tensor) -> tuple[Tensor, Tensor]:
        """(N, 3) positions -> sigma (N,) float32 >= 0 (0 outside the box), features (N, geo_features)."""
        from nerf_lab.engine.occupancy import box_coordinates

        unit, inside = box_coordinates(points, self.aabb)
        h = linear_relu(self.encoding(unit), self.density_hidden, fused=self.fuse_linear_relu)
        out = self.density_out(h)
        sigma = truncated_exp(_at_least_float32(out[:, 0])) * inside
        return sigma, out[:, 1:]

    def _rgb(self, features: Tensor, view: Tensor | None) -> Tensor:
        """Geometry features (N, G) and the per-sample direction term (N, C) or None -> rgb (N, 3)."""
        h = self.color_geo(features) if self.color_geo is not None else 0.0
        h = F.relu(h + view if view is not None else h, inplace=True)
        for layer in self.color_hidden:
            h = linear_relu(h, layer, fused=self.fuse_linear_relu)
        return torch.sigmoid(_at_least_float32(self.rgb_head(h)))

    def _view(self, directions: Tensor) -> Tensor | None:
        """(R, 3) unit directions -> (R, color_width) first-layer term, or None without view directions."""
        if self.color_dir is None:
            return None
        from nerf_lab.engine.hashgrid import spherical_harmonics

        return self.color_dir(spherical_harmonics(directions))

    def density(self, positions: Tensor) -> Tensor:
        """(..., 3) positions -> (...) densities, float32, >= 0."""
        return self._geometry(positions.reshape(-1, 3))[0].reshape(positions.shape[:-1])

    def forward(self, positions: Tensor, directions: Tensor) -> tuple[Tensor, Tensor]:
        """positions (R, S, 3), directions (R, 3) -> rgb (R, S, 3) in [0, 1], sigma (R, S) >= 0."""
        return every_sample(self, positions, directions)

    def forward_packed(self, points: Tensor, directions: Tensor, ray_index: Tensor) -> tuple[Tensor, Tensor]:
        """points (N, 3), directions (R, 3), ray_index (N,) -> rgb (N, 3) in [0, 1], sigma (N,) >= 0."""
        sigma, features = self._geometry(points)
        view = self._view(directions)
        # index_select, not view[ray_index]: its backward is an index_add, not a slower accumulating index_put
        return self._rgb(features, None if view is None else view.index_select(0, ray_index)), sigma


class VoxelGridField(nn.Module):
    """A radiance field that is a grid and nothing else (DVGO, Sun et al. 2022; Plenoxels, Fridovich-Keil
    et al. 2022): at each point the levels' trilinear interpolations (``nerf_lab.engine.voxels``), summed, give a
    log-density and, per colour channel, the coefficients of ``sh_degree`` spherical harmonics of the view
    direction (degree 0: a colour that does not depend on it); density ``exp(raw + density_bias)``
    (truncated as the hash grid's), colour the sigmoid of the harmonics' sum.

    Positions are normalised to [0, 1]³ over ``aabb``; outside it the density is 0. The table starts at 0
    (density ``exp(density_bias)`` everywhere, grey). ``tv_weight`` > 0: :meth:`regularization` is
    Plenoxels' total variation over ``tv_vertices`` random vertices a step, times that weight.
    """

    def __init__(self, aabb: Sequence[float] = (-1.0, -1.0, -1.0, 1.0, 1.0, 1.0),
                 levels: Sequence[Sequence[int]] = ((64, 48, 32), (256, 192, 64)), sh_degree: int = 0,
                 use_viewdirs: bool = True, density_bias: float = -2.0, tv_weight: float = 0.0,
                 tv_vertices: int = 65536) -> None:
        super().__init__()
        from nerf_lab.engine.occupancy import checked_box
        from nerf_lab.engine.voxels import checked_levels, vertex_count

        if sh_degree not in (0, 1, 2, 3):
            raise UserInputError(f"VoxelGridField: sh_degree must be 0, 1, 2 or 3, got {sh_degree!r}")
        if tv_weight < 0 or tv_vertices < 1:
            raise UserInputError(f"VoxelGridField: need tv_weight >= 0 and tv_vertices >= 1, got {tv_weight}, {tv_vertices}")
        self.register_buffer("aabb", torch.tensor(checked_box(aabb), dtype=torch.float32), persistent=False)
        self.shapes = checked_levels(levels)
        self.n_harmonics = (sh_degree + 1) ** 2 if use_viewdirs else 1
        self.density_bias, self.tv_weight, self.tv_vertices = float(density_bias), float(tv_weight), int(tv_vertices)
        self.table = nn.Parameter(torch.zeros(vertex_count(self.shapes), 1 + 3 * self.n_harmonics))
        self.table.no_weight_decay = True

    def _raw(self, points: Tensor) -> tuple[Tensor, Tensor]:
        """(N, 3) positions -> raw values (N, 1 + 3·harmonics) and whether each lies in the box (N,)."""
        from nerf_lab.engine.occupancy import box_coordinates
        from nerf_lab.engine.voxels import interpolate

        unit, inside = box_coordinates(points, self.aabb)
        return interpolate(unit, self.table, self.shapes), inside

    def _sigma(self, raw: Tensor, inside: Tensor) -> Tensor:
        return truncated_exp(raw[:, 0] + self.density_bias) * inside

    def density(self, positions: Tensor) -> Tensor:
        """(..., 3) positions -> (...) densities, float32, >= 0."""
        raw, inside = self._raw(positions.reshape(-1, 3))
        return self._sigma(raw, inside).reshape(positions.shape[:-1])

    def forward(self, positions: Tensor, directions: Tensor) -> tuple[Tensor, Tensor]:
        """positions (R, S, 3), directions (R, 3) -> rgb (R, S, 3) in [0, 1], sigma (R, S) >= 0."""
        return every_sample(self, positions, directions)

    def forward_packed(self, points: Tensor, directions: Tensor, ray_index: Tensor) -> tuple[Tensor, Tensor]:
        """points (N, 3), directions (R, 3), ray_index (N,) -> rgb (N, 3) in [0, 1], sigma (N,) >= 0."""
        raw, inside = self._raw(points)
        coefficients = raw[:, 1:].reshape(-1, 3, self.n_harmonics)
        if self.n_harmonics == 1:
            return torch.sigmoid(coefficients[..., 0]), self._sigma(raw, inside)
        from nerf_lab.engine.hashgrid import _SH_C0, spherical_harmonics

        basis = spherical_harmonics(directions)[:, : self.n_harmonics] / _SH_C0  # (R, K), the constant term 1
        return torch.sigmoid((coefficients * basis.index_select(0, ray_index)[:, None, :]).sum(-1)), self._sigma(raw, inside)

    def regularization(self, generator: torch.Generator | None = None) -> Tensor | None:
        """``tv_weight`` × the total variation over ``tv_vertices`` random vertices (() tensor), or None at 0."""
        if self.tv_weight == 0:
            return None
        from nerf_lab.engine.voxels import total_variation

        return self.tv_weight * total_variation(self.table, self.shapes, self.tv_vertices, generator)
