"""The hash encoding against a direct per-point computation, its gradients against finite differences,
the spherical harmonics' orthonormality, and the hash-grid field."""

from __future__ import annotations

import math

import pytest
import torch

from nerf_lab.engine.fields import HashGridField, truncated_exp
from nerf_lab.errors import UserInputError
from nerf_lab.engine.hashgrid import (
    METHODS,
    PRIMES,
    HashEncoding,
    _wrap,
    fused_hash_encode,
    hash_encode,
    level_resolutions,
    level_sizes,
    spherical_harmonics,
)


def direct_encoding(point: list[float], table: torch.Tensor, resolutions: list[int], sizes: list[int]) -> torch.Tensor:
    """One point's encoding with Python numbers: its cell's 8 corners per level, each corner's table row
    (row-major on a dense level, the spatial hash on a hashed one) weighted trilinearly."""
    features, offset = [], 0
    for res, size in zip(resolutions, sizes):
        pos = [min(max(c, 0.0), 1.0) * res for c in point]
        base = [min(math.floor(p), res - 1) for p in pos]
        frac = [p - b for p, b in zip(pos, base)]
        acc = torch.zeros(table.shape[1], dtype=table.dtype)
        for dx in (0, 1):
            for dy in (0, 1):
                for dz in (0, 1):
                    x, y, z = base[0] + dx, base[1] + dy, base[2] + dz
                    if (res + 1) ** 3 <= size:
                        index = x + (res + 1) * y + (res + 1) ** 2 * z
                    else:
                        index = ((x * PRIMES[0]) ^ (y * PRIMES[1]) ^ (z * PRIMES[2])) % size
                    weight = ((frac[0] if dx else 1 - frac[0]) * (frac[1] if dy else 1 - frac[1])
                              * (frac[2] if dz else 1 - frac[2]))
                    acc = acc + weight * table[offset + index]
        features.append(acc)
        offset += size
    return torch.cat(features)


def test_level_resolutions_grow_geometrically_from_base_to_max():
    res = level_resolutions(16, 16, 2048)
    assert res[0] == 16 and res[-1] == 2048 and len(res) == 16
    ratios = [b / a for a, b in zip(res, res[1:])]
    assert all(abs(r - ratios[0]) < 0.1 for r in ratios)
    assert level_sizes([4, 100], 1000) == [125, 1000]  # 5^3 vertices fit; 101^3 do not


@pytest.mark.parametrize("method", METHODS)
def test_hash_encoding_matches_a_direct_per_point_computation(method):
    torch.manual_seed(0)
    enc = HashEncoding(n_levels=6, n_features=3, log2_table_size=10, base_resolution=2, max_resolution=64,
                       method=method).double()
    enc.table.data.normal_()
    dense = [(r + 1) ** 3 <= s for r, s in zip(enc.resolutions, enc.sizes)]
    assert any(dense) and not all(dense)  # both kinds of level are exercised
    points = torch.cat([torch.rand(40, 3, dtype=torch.float64),
                        torch.tensor([[0.0, 0.0, 0.0], [1.0, 1.0, 1.0], [1.0, 0.0, 0.5], [1.3, -0.2, 0.5]],
                                     dtype=torch.float64)])  # corners, a far face, outside (clamped)
    got = enc(points)
    assert got.shape == (points.shape[0], 6 * 3)
    want = torch.stack([direct_encoding(p.tolist(), enc.table.detach(), enc.resolutions, enc.sizes) for p in points])
    torch.testing.assert_close(got, want, rtol=1e-12, atol=1e-12)


def test_both_gather_methods_give_the_same_values_and_table_gradients():
    torch.manual_seed(1)
    enc = HashEncoding(n_levels=8, n_features=2, log2_table_size=12, base_resolution=4, max_resolution=256)
    enc.table.data.normal_()
    x = torch.rand(500, 3)
    outs, grads = [], []
    for method in METHODS:
        enc.method = method
        enc.table.grad = None
        out = enc(x)
        (out * torch.linspace(-1, 1, out.numel()).reshape(out.shape)).sum().backward()
        outs.append(out.detach())
        grads.append(enc.table.grad.clone())
    torch.testing.assert_close(outs[0], outs[1], rtol=1e-5, atol=1e-6)
    torch.testing.assert_close(grads[0], grads[1], rtol=1e-5, atol=1e-6)


@pytest.mark.parametrize("method", METHODS)
def test_hash_encoding_gradients_match_finite_differences(method):
    torch.manual_seed(2)
    resolutions = level_resolutions(3, 2, 9)
    sizes = level_sizes(resolutions, 2**6)  # the finest level is hashed
    assert sizes[-1] < (resolutions[-1] + 1) ** 3
    table = torch.randn(sum(sizes), 2, dtype=torch.float64, requires_grad=True)
    # points away from cell faces, so that the finite differences stay inside one cell per level
    x = (0.1 + 0.8 * torch.rand(6, 3, dtype=torch.float64)).requires_grad_(method == "index_select")
    assert torch.autograd.gradcheck(lambda t, p: hash_encode(p, t, resolutions, sizes, method), (table, x), eps=1e-6,
                                    atol=1e-6)


def test_far_face_points_index_inside_the_table():
    enc = HashEncoding(n_levels=4, n_features=2, log2_table_size=8, base_resolution=3, max_resolution=40)
    x = torch.tensor([[1.0, 1.0, 1.0], [1.0, 0.0, 1.0], [0.0, 1.0, 0.0]])
    assert torch.isfinite(enc(x)).all()


def test_spherical_harmonics_are_orthonormal_over_the_sphere():
    torch.manual_seed(3)
    d = torch.randn(400_000, 3, dtype=torch.float64)
    d = d / d.norm(dim=-1, keepdim=True)
    y = spherical_harmonics(d)
    assert y.shape == (400_000, 16)
    gram = 4 * math.pi * (y.T @ y) / d.shape[0]  # E[Y_i Y_j] · 4π = δ_ij
    torch.testing.assert_close(gram, torch.eye(16, dtype=torch.float64), atol=0.03, rtol=0)


def test_truncated_exp_is_exp_with_a_bounded_gradient():
    x = torch.tensor([-3.0, 0.0, 2.0, 40.0], requires_grad=True)
    y = truncated_exp(x)
    torch.testing.assert_close(y.detach(), torch.exp(x.detach()))
    y.sum().backward()
    torch.testing.assert_close(x.grad, torch.exp(x.detach().clamp(max=15.0)))


def small_field(**kw) -> HashGridField:
    args = dict(aabb=(-1, -1, -1, 1, 1, 1), n_levels=4, n_features=2, log2_table_size=10, base_resolution=4,
                max_resolution=32, width=16, geo_features=7, color_layers=2, color_width=16)
    return HashGridField(**{**args, **kw})


def test_hash_grid_field_shapes_range_and_zero_density_outside_its_box():
    torch.manual_seed(4)
    field = small_field()
    positions = torch.rand(5, 7, 3) * 4 - 2  # some inside [-1, 1]^3, some outside
    directions = torch.nn.functional.normalize(torch.randn(5, 3), dim=-1)
    rgb, sigma = field(positions, directions)
    assert rgb.shape == (5, 7, 3) and sigma.shape == (5, 7)
    assert ((rgb >= 0) & (rgb <= 1)).all() and (sigma >= 0).all()
    outside = (positions.abs() > 1).any(dim=-1)
    assert outside.any() and (~outside).any()
    assert (sigma[outside] == 0).all() and (sigma[~outside] > 0).all()
    torch.testing.assert_close(field.density(positions), sigma)


def test_hash_grid_field_packed_evaluation_equals_the_full_one():
    torch.manual_seed(5)
    field = small_field()
    positions = torch.rand(4, 6, 3) * 2 - 1
    directions = torch.nn.functional.normalize(torch.randn(4, 3), dim=-1)
    rgb, sigma = field(positions, directions)
    keep = torch.rand(4, 6) > 0.4
    rays, samples = keep.nonzero(as_tuple=True)
    rgb_p, sigma_p = field.forward_packed(positions[rays, samples], directions, rays)
    torch.testing.assert_close(rgb_p, rgb[rays, samples])
    torch.testing.assert_close(sigma_p, sigma[rays, samples])


@pytest.mark.parametrize("autocast", [False, True], ids=["fp32", "bf16-mixed"])
def test_a_few_hash_grid_training_steps_are_finite_and_lower_the_loss(autocast):
    from nerf_lab.training.optim import adam
    from nerf_lab.engine.volume_rendering import RaySamplingConfig, render_rays

    torch.manual_seed(6)
    field = small_field()
    optimizer = adam(field.parameters(), lr=1e-2, betas=(0.9, 0.99), eps=1e-15, weight_decay=1e-6)
    assert [g["weight_decay"] for g in optimizer.param_groups] == [1e-6, 0.0]  # the table is not decayed
    assert optimizer.param_groups[1]["params"] == [field.encoding.table]
    sampling = RaySamplingConfig(n_coarse=32, n_fine=0, near=1.0, far=5.0, last_delta=None)
    origins = torch.tensor([[0.0, 0.0, 3.0]]).expand(64, 3)
    directions = torch.nn.functional.normalize(torch.randn(64, 3) * 0.2 + torch.tensor([0.0, 0.0, -1.0]), dim=-1)
    target = torch.tensor([0.9, 0.2, 0.1]).expand(64, 3)
    losses = []
    for _ in range(20):
        with torch.autocast("cpu", dtype=torch.bfloat16, enabled=autocast):
            out = render_rays(field, None, origins, directions, sampling, torch.ones(3), perturb=True)
            loss = torch.mean((out["rgb"] - target) ** 2)
        assert torch.isfinite(loss)
        optimizer.zero_grad()
        loss.backward()
        assert all(torch.isfinite(p.grad).all() for p in field.parameters() if p.grad is not None)
        optimizer.step()
        losses.append(float(loss.detach()))
    assert losses[-1] < 0.5 * losses[0]


def test_compiled_encoding_equals_the_eager_one():
    torch.manual_seed(7)
    eager = HashEncoding(n_levels=4, n_features=2, log2_table_size=10, base_resolution=4, max_resolution=64)
    compiled = HashEncoding(n_levels=4, n_features=2, log2_table_size=10, base_resolution=4, max_resolution=64,
                            compile=True)
    compiled.table.data.copy_(eager.table.data.normal_())
    for n in (300, 123):  # a second batch size reuses the (dynamic) compiled kernel
        x = torch.rand(n, 3)
        a, b = eager(x), compiled(x)
        torch.testing.assert_close(a, b, rtol=1e-5, atol=1e-6)
        a.sum().backward()
        b.sum().backward()
    torch.testing.assert_close(eager.table.grad, compiled.table.grad, rtol=1e-5, atol=1e-5)


@pytest.mark.parametrize("log2_table_size", [10, 12])
def test_fused_encoding_equals_the_level_major_one_with_and_without_grad(log2_table_size):
    """fused_hash_encode (the form torch.compile gets) against hash_encode, eagerly: values and the table's gradient,
    on a layout with dense levels and hashed ones."""
    torch.manual_seed(3)
    enc = HashEncoding(n_levels=5, n_features=3, log2_table_size=log2_table_size, base_resolution=4, max_resolution=96)
    assert any((r + 1) ** 3 <= s for r, s in zip(enc.resolutions, enc.sizes))
    assert any((r + 1) ** 3 > s for r, s in zip(enc.resolutions, enc.sizes))
    table = enc.table.detach().normal_().requires_grad_()
    x = torch.rand(257, 3)
    reference = hash_encode(x, table, enc.resolutions, enc.sizes)
    fused = fused_hash_encode(x, table, enc.resolutions, enc.sizes)
    torch.testing.assert_close(fused, reference)
    with torch.no_grad():
        torch.testing.assert_close(fused_hash_encode(x, table, enc.resolutions, enc.sizes), reference)
    weights = torch.randn_like(reference)
    (grad_reference,) = torch.autograd.grad((reference * weights).sum(), table)
    (grad_fused,) = torch.autograd.grad((fused * weights).sum(), table)
    torch.testing.assert_close(grad_fused, grad_reference)


def test_a_table_size_that_is_not_a_power_of_two_hashes_by_remainder():
    hashed = torch.tensor([5, 17, 1023, 4096 + 7])
    assert _wrap(hashed, torch.tensor(1000), [1000]).tolist() == [5, 17, 23, 103]
    assert _wrap(hashed, torch.tensor(1024), [1024]).tolist() == [5, 17, 1023, 7]


def test_compile_auto_follows_the_compiler_and_rejects_other_values(monkeypatch):
    from nerf_lab.engine import hashgrid

    monkeypatch.setattr(hashgrid, "compiler_available", lambda: False)
    assert HashEncoding(n_levels=2, log2_table_size=8, max_resolution=32, compile="auto").compile is False
    monkeypatch.setattr(hashgrid, "compiler_available", lambda: True)
    assert HashEncoding(n_levels=2, log2_table_size=8, max_resolution=32, compile="auto").compile is True
    with pytest.raises(UserInputError, match="true, false or auto"):
        HashEncoding(n_levels=2, log2_table_size=8, max_resolution=32, compile="yes")


def test_an_encoding_that_does_not_compile_warns_once_and_runs_eagerly(monkeypatch, caplog):
    """Where torch.compile fails (no C++ compiler, an unsupported platform), the first call warns and every call
    gives the eager encoding's values and gradient."""
    import logging

    from nerf_lab.engine import hashgrid

    def broken_compile(function, **options):
        def compiled(*args):
            raise RuntimeError("no working C++ compiler found\nmore detail")
        return compiled

    monkeypatch.setattr(torch, "compile", broken_compile)
    monkeypatch.setattr(hashgrid, "_COMPILED", {})
    torch.manual_seed(2)
    enc = HashEncoding(n_levels=3, n_features=2, log2_table_size=9, base_resolution=4, max_resolution=40, compile=True)
    x = torch.rand(50, 3)
    with caplog.at_level(logging.WARNING, logger="nerf_lab.engine.compiling"):
        with torch.no_grad():
            plain = [enc(x), enc(x)]
        first, second = enc(x), enc(x)
        first.sum().backward()
        second.sum().backward()
    warnings = [r.getMessage() for r in caplog.records if "torch.compile failed" in r.getMessage()]
    assert warnings == [f"hash encoding{part}: torch.compile failed (no working C++ compiler found); running eagerly"
                        for part in ("", " (training)", " (the table's gradient)")]  # each part once
    table = enc.table.detach().clone().requires_grad_()
    reference = hash_encode(x, table, enc.resolutions, enc.sizes)
    for got in (*plain, first, second):
        torch.testing.assert_close(got, reference)
    (expected,) = torch.autograd.grad(2 * reference.sum(), table)
    torch.testing.assert_close(enc.table.grad, expected)


def test_nerf_lab_compile_0_turns_auto_off_and_a_compiler_turns_it_on(monkeypatch):
    from nerf_lab.engine import hashgrid

    monkeypatch.setattr("shutil.which", lambda name: "/usr/bin/" + name if name == "g++" else None)
    for off in ("0", "false", "OFF", " no "):
        monkeypatch.setenv(hashgrid.COMPILE_VARIABLE, off)
        assert hashgrid.compiler_available() is False
    monkeypatch.setenv(hashgrid.COMPILE_VARIABLE, "1")
    assert hashgrid.compiler_available() is True
    monkeypatch.delenv(hashgrid.COMPILE_VARIABLE)
    assert hashgrid.compiler_available() is True
    monkeypatch.setattr("shutil.which", lambda name: None)
    assert hashgrid.compiler_available() is False


def test_a_table_gradient_that_does_not_compile_warns_once_and_runs_eagerly(monkeypatch, caplog):
    """The compiled encoding's forward and its table gradient compile apart (different threads): where only the
    gradient's compile fails, the backward warns once and gives the eager gradient."""
    import logging

    from nerf_lab.engine import hashgrid

    real_compile = torch.compile

    def compile_all_but_the_gradient(function, **options):
        if function is hashgrid.fused_hash_encode_backward:
            def broken(*args):
                raise RuntimeError("scatter kernel failed")
            return broken
        return real_compile(function, **options)

    monkeypatch.setattr(torch, "compile", compile_all_but_the_gradient)
    monkeypatch.setattr(hashgrid, "_COMPILED", {})
    torch.manual_seed(4)
    enc = HashEncoding(n_levels=3, n_features=2, log2_table_size=9, base_resolution=4, max_resolution=41, compile=True)
    table = enc.table.detach().clone().requires_grad_()
    x = torch.rand(60, 3)
    weights = torch.randn(60, enc.out_dim)
    (reference,) = torch.autograd.grad((hash_encode(x, table, enc.resolutions, enc.sizes) * weights).sum(), table)
    with caplog.at_level(logging.WARNING, logger="nerf_lab.engine.compiling"):
        for _ in range(2):
            enc.table.grad = None
            (enc(x) * weights).sum().backward()
            torch.testing.assert_close(enc.table.grad, reference, rtol=1e-5, atol=1e-6)
    warnings = [r.getMessage() for r in caplog.records if "torch.compile failed" in r.getMessage()]
    assert warnings == ["hash encoding (the table's gradient): torch.compile failed (scatter kernel failed); "
                        "running eagerly"]


def test_the_table_gradient_from_saved_corners_equals_autograd_s():
    """fused_hash_encode_backward (the compiled encoding's backward, eagerly) against autograd through
    fused_hash_encode, on dense and hashed levels."""
    from nerf_lab.engine.hashgrid import fused_corners, fused_hash_encode_backward, fused_hash_encode_with_corners

    torch.manual_seed(5)
    enc = HashEncoding(n_levels=5, n_features=3, log2_table_size=10, base_resolution=4, max_resolution=96)
    table = enc.table.detach().normal_().requires_grad_()
    x = torch.rand(200, 3)
    grad_features = torch.randn(200, enc.out_dim)
    (expected,) = torch.autograd.grad((fused_hash_encode(x, table, enc.resolutions, enc.sizes) * grad_features).sum(),
                                      table)
    features, idx, weights = fused_hash_encode_with_corners(x, table.detach(), enc.resolutions, enc.sizes)
    torch.testing.assert_close(features, fused_hash_encode(x, table.detach(), enc.resolutions, enc.sizes))
    reference_idx, reference_weights = fused_corners(x, enc.resolutions, enc.sizes)
    assert torch.equal(idx, reference_idx) and torch.equal(weights, reference_weights)
    got = fused_hash_encode_backward(idx, weights, grad_features, table.shape[0])
    torch.testing.assert_close(got, expected, rtol=1e-5, atol=1e-6)
