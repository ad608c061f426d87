"""Numerical stability of compositing, sampling, encoding and training: finite values and gradients and the
expected limits at degenerate inputs, in float64, float32 and under bf16 autocast (float32 inputs)."""

from __future__ import annotations

import contextlib
import csv
import math
import statistics
import time
from pathlib import Path

import pytest
import torch
from conftest import compose_train
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from nerf_lab.engine.device import cpu_has_bf16
from nerf_lab.engine.encoding import frequency_encode
from nerf_lab.engine.fields import NeRFField
from nerf_lab.engine.volume_rendering import LAST_DELTA, MAX_DENSITY, RaySamplingConfig, composite, render_rays
from nerf_lab.engine.sampling import midpoints, pdf_samples, stratified_samples

MODES = ["float64", "float32", "bf16-autocast"]
#: Compositing also takes what a field under bf16 autocast hands it: bf16 densities and colours (cast
#: explicitly: autocast itself lowers only matmuls, so "bf16-autocast" alone runs these functions in float32).
COMPOSITE_MODES = [*MODES, "bf16-inputs"]
INF, NAN = float("inf"), float("nan")


def dtype_of(mode: str) -> torch.dtype:
    """The working dtype of a mode (bf16 autocast runs on float32 inputs; bf16 inputs composite in float32)."""
    return torch.float64 if mode == "float64" else torch.float32


def field_dtype_of(mode: str) -> torch.dtype:
    """The dtype of the densities and colours a field hands to compositing in ``mode``."""
    return torch.bfloat16 if mode == "bf16-inputs" else dtype_of(mode)


def region(mode: str):
    return torch.autocast("cpu", dtype=torch.bfloat16) if mode == "bf16-autocast" else contextlib.nullcontext()


@pytest.fixture(autouse=True)
def one_thread():
    """On a shared 2-core machine two intra-op threads spin against each other (>1 s a training step); one
    thread is ~10x faster for these small tensors. Restored after each test."""
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(threads)


def check_composite(mode, sigma, t, rgb=None, background=None, **kwargs) -> dict[str, torch.Tensor]:
    """composite() in ``mode``, with the invariants every case shares: working dtype (never bf16), finite
    outputs, weights >= 0 summing to <= 1 + 1e-6 and equal to opacity, depth in [t0, t_last], and finite
    gradients of every output w.r.t. sigma and rgb."""
    dtype, field_dtype = dtype_of(mode), field_dtype_of(mode)
    sigma = torch.as_tensor(sigma, dtype=torch.float64).to(field_dtype).requires_grad_()
    t = torch.as_tensor(t, dtype=torch.float64).to(dtype)
    rgb = (torch.rand(*sigma.shape, 3, generator=torch.Generator().manual_seed(0), dtype=torch.float64)
           if rgb is None else torch.as_tensor(rgb, dtype=torch.float64)).to(field_dtype).requires_grad_()
    bg = None if background is None else torch.as_tensor(background, dtype=torch.float64).to(dtype)
    with region(mode):
        out = composite(rgb, sigma, t, bg, **kwargs)
    for key, value in out.items():
        assert value.dtype == dtype, (key, value.dtype)
        assert torch.isfinite(value).all(), (key, value)
    w = out["weights"].detach()
    assert (w >= 0).all()
    assert (w.sum(-1) <= 1 + 1e-6).all(), w.sum(-1)
    torch.testing.assert_close(out["opacity"].detach(), w.sum(-1))
    assert ((out["depth"] >= t[:, 0]) & (out["depth"] <= t[:, -1])).all()
    for key, value in out.items():
        grads = torch.autograd.grad(value.sum(), [sigma, rgb], retain_graph=True, allow_unused=True)
        for name, g in zip(("sigma", "rgb"), grads):
            assert g is None or torch.isfinite(g).all(), f"d {key} / d {name} not finite: {g}"
    return {k: v.detach() for k, v in out.items()} | {"_rgb": rgb.detach().to(dtype)}  # bf16 colours exactly


T8 = torch.linspace(2.0, 6.0, 8, dtype=torch.float64).expand(3, 8)
BG = [0.2, 0.4, 0.6]


# ------------------------------------------------------------------ compositing

@pytest.mark.parametrize("mode", COMPOSITE_MODES)
def test_zero_density_gives_zero_weights_and_the_background(mode):
    out = check_composite(mode, torch.zeros(3, 8), T8, background=BG)
    assert (out["weights"] == 0).all() and (out["opacity"] == 0).all()
    torch.testing.assert_close(out["rgb"], torch.tensor(BG, dtype=out["rgb"].dtype).expand(3, 3))
    torch.testing.assert_close(out["depth"], T8[:, -1].to(out["depth"].dtype))  # documented: t_last when empty
    black = check_composite(mode, torch.zeros(3, 8), T8, background=None)
    assert (black["rgb"] == 0).all()


@pytest.mark.parametrize("mode", COMPOSITE_MODES)
def test_huge_density_puts_all_weight_on_the_first_sample(mode):
    out = check_composite(mode, torch.full((3, 8), 1e8), T8, background=BG)
    expected = torch.zeros(3, 8, dtype=out["weights"].dtype)
    expected[:, 0] = 1.0
    torch.testing.assert_close(out["weights"], expected, rtol=0, atol=1e-6)
    torch.testing.assert_close(out["rgb"], out["_rgb"][:, 0])
    torch.testing.assert_close(out["depth"], T8[:, 0].to(out["depth"].dtype))
    # a huge density further along: everything before it shows, nothing after it
    sigma = torch.zeros(3, 8)
    sigma[:, 5] = 1e8
    out = check_composite(mode, sigma, T8, background=BG)
    assert float(out["weights"][:, 5].min()) == pytest.approx(1.0) and out["weights"][:, 6:].abs().max() == 0


@pytest.mark.parametrize("mode", COMPOSITE_MODES)
@pytest.mark.parametrize("huge", [INF, MAX_DENSITY, 1e30, 3e38])
def test_infinite_density_is_clamped_to_the_same_finite_result_as_1e8(mode, huge):
    reference = check_composite(mode, torch.full((3, 8), 1e8), T8, background=BG)
    out = check_composite(mode, torch.full((3, 8), huge, dtype=torch.float64), T8, background=BG)
    for key in ("weights", "opacity", "depth", "rgb"):
        torch.testing.assert_close(out[key], reference[key], rtol=0, atol=1e-6)
    # mixed: infinite density in the middle of empty space, and after an ordinary one
    sigma = torch.tensor([[0, 0, INF, 0, 0, 0, 0, 0], [0.5, 0.5, INF, 1, 1, 1, 1, 1], [0, 0, 0, 0, 0, 0, 0, INF]])
    out = check_composite(mode, sigma, T8, background=BG)
    assert out["weights"][:, 3:7].abs().max() == 0
    assert float(out["opacity"].min()) == pytest.approx(1.0)


@pytest.mark.parametrize("mode", MODES)
@pytest.mark.parametrize("where", [0, 3, 7, "after_opaque", "one_ray", "all"])
@pytest.mark.parametrize("with_rgb", [True, False])
def test_nan_density_raises_floating_point_error(mode, where, with_rgb):
    sigma = torch.ones(3, 8, dtype=dtype_of(mode))
    if where == "after_opaque":
        sigma[:, 2], sigma[:, 5] = INF, NAN
    elif where == "one_ray":
        sigma[1, 4] = NAN
    elif where == "all":
        sigma[:] = NAN
    else:
        sigma[:, where] = NAN
    rgb = torch.rand(3, 8, 3, dtype=sigma.dtype) if with_rgb else None
    with region(mode), pytest.raises(FloatingPointError, match="NaN"):
        composite(rgb, sigma, T8.to(sigma.dtype), torch.ones(3, dtype=sigma.dtype))


@pytest.mark.parametrize("mode", COMPOSITE_MODES)
def test_zero_length_intervals_from_repeated_depths(mode):
    t = torch.tensor([[2.0, 2.0, 3.0, 3.0, 4.0]])
    out = check_composite(mode, torch.ones(1, 5), t, background=BG)
    e = math.exp(-1.0)
    expected = torch.tensor([[0.0, 1 - e, 0.0, e * (1 - e), e * e]], dtype=out["weights"].dtype)
    torch.testing.assert_close(out["weights"], expected)
    torch.testing.assert_close(out["opacity"], torch.ones(1, dtype=out["opacity"].dtype))
    # huge density on a zero-length interval absorbs nothing there; the next real interval does
    sigma = torch.tensor([[1e8, 1e8, 1e8, 0.0, 0.0]])
    out = check_composite(mode, sigma, t, background=BG)
    assert out["weights"][0, 0] == 0 and float(out["weights"][0, 1]) == pytest.approx(1.0)
    assert float(out["depth"][0]) == pytest.approx(2.0)


@pytest.mark.parametrize("mode", COMPOSITE_MODES)
@pytest.mark.parametrize("sigma_value", [0.0, 1e-6, 1.0, 1e8, INF])
def test_near_equals_far(mode, sigma_value):
    t = torch.full((2, 6), 3.5)
    out = check_composite(mode, torch.full((2, 6), sigma_value), t, background=BG)
    torch.testing.assert_close(out["depth"], torch.full((2,), 3.5, dtype=out["depth"].dtype))
    if sigma_value == 0.0:
        assert (out["weights"] == 0).all()
        torch.testing.assert_close(out["rgb"], torch.tensor(BG, dtype=out["rgb"].dtype).expand(2, 3))
    else:  # every interval has length 0 except the "infinite" last one, which takes everything
        assert (out["weights"][:, :-1] == 0).all()
        torch.testing.assert_close(out["weights"][:, -1], torch.ones(2, dtype=out["weights"].dtype))
        torch.testing.assert_close(out["rgb"], out["_rgb"][:, -1])


@pytest.mark.parametrize("mode", COMPOSITE_MODES)
@pytest.mark.parametrize("sigma_value", [0.0, 1e-6, 1.0, INF])
def test_single_sample_per_ray(mode, sigma_value):
    t = torch.tensor([[2.0], [4.0]])
    out = check_composite(mode, torch.full((2, 1), sigma_value), t, background=BG)
    assert out["weights"].shape == (2, 1)
    torch.testing.assert_close(out["depth"], t[:, 0].to(out["depth"].dtype))
    expected = 0.0 if sigma_value == 0 else 1.0  # sigma * LAST_DELTA >= 1e4 for sigma >= 1e-6
    torch.testing.assert_close(out["opacity"], torch.full((2,), expected, dtype=out["opacity"].dtype))


@pytest.mark.parametrize("mode", COMPOSITE_MODES)
def test_last_interval_is_infinite(mode):
    t = torch.tensor([[2.0, 3.0, 4.0]])
    empty_last = check_composite(mode, torch.tensor([[0.5, 0.5, 0.0]]), t, background=BG)
    assert empty_last["weights"][0, -1] == 0
    assert float(empty_last["opacity"][0]) == pytest.approx(1 - math.exp(-1.0), rel=1e-6)
    for last in (1e-6, 1.0, 1e8, INF):  # any density on the last sample absorbs the rest
        out = check_composite(mode, torch.tensor([[0.5, 0.5, last]]), t, background=BG)
        assert float(out["weights"][0, -1]) == pytest.approx(math.exp(-1.0), rel=1e-6)
        assert float(out["opacity"][0]) == pytest.approx(1.0, abs=1e-6)
    # a finite last_delta is honoured
    out = check_composite(mode, torch.tensor([[0.0, 0.0, 2.0]]), t, background=BG, last_delta=0.5)
    assert float(out["opacity"][0]) == pytest.approx(1 - math.exp(-1.0), rel=1e-6)
    assert LAST_DELTA == 1e10 and MAX_DENSITY * LAST_DELTA < torch.finfo(torch.float32).max


def test_bfloat16_inputs_under_autocast_composite_in_float32():
    # a field under autocast may hand back bf16 colours and densities; compositing stays float32
    sigma = torch.rand(4, 16).to(torch.bfloat16).requires_grad_()
    rgb = torch.rand(4, 16, 3).to(torch.bfloat16).requires_grad_()
    t = torch.linspace(2, 6, 16).expand(4, 16)
    with torch.autocast("cpu", dtype=torch.bfloat16):
        out = composite(rgb, sigma, t, torch.ones(3))
    assert all(v.dtype == torch.float32 for v in out.values())
    out["rgb"].sum().backward()
    assert torch.isfinite(sigma.grad.float()).all() and torch.isfinite(rgb.grad.float()).all()


@pytest.mark.parametrize("mode", COMPOSITE_MODES)
def test_tiny_densities_keep_finite_depth_gradients(mode):
    # the depth normalisation divides by the opacity; at opacity ~1e-35 its square underflows and the
    # quotient's gradient overflowed to inf (found by test_composite_properties: one sample, sigma 1e-45)
    for value in (1e-30, 1e-38, 1e-45):
        check_composite(mode, torch.full((2, 8), value), T8[:2], background=BG)
    out = check_composite(mode, torch.tensor([[1e-45]]), torch.tensor([[57.375]]))
    assert float(out["depth"][0]) == 57.375
    check_composite(mode, torch.tensor([[0.0, 1e-45, 0.0, 0.0]]), torch.tensor([[2.0, 3.0, 5.0, 5.0]]), last_delta=1.0)


@pytest.mark.parametrize("mode", MODES)
def test_render_rays_under_every_precision_has_finite_gradients(mode):
    torch.manual_seed(0)
    coarse = NeRFField(depth=2, width=16, skips=[], pos_freqs=4, dir_freqs=2)
    fine = NeRFField(depth=2, width=16, skips=[], pos_freqs=4, dir_freqs=2)
    if mode == "float64":
        coarse, fine = coarse.double(), fine.double()
    origins = torch.zeros(8, 3, dtype=dtype_of(mode)) + torch.tensor([0.0, 0.0, -4.0], dtype=dtype_of(mode))
    directions = torch.nn.functional.normalize(torch.randn(8, 3, dtype=dtype_of(mode)) * 0.1
                                               + torch.tensor([0.0, 0.0, 1.0], dtype=dtype_of(mode)), dim=-1)
    with region(mode):
        out = render_rays(coarse, fine, origins, directions, RaySamplingConfig(8, 8, 2.0, 6.0),
                          torch.ones(3), perturb=True)
    assert int(out.pop("samples")) == 8 * (8 + 16)  # the field evaluations: 8 coarse, 8 + 8 fine per ray
    for key, value in out.items():  # float64 too once fields.py keeps a float64 field's outputs float64
        assert value.dtype == torch.float32 or (mode == "float64" and value.dtype == torch.float64), key
        assert torch.isfinite(value).all(), key
    (out["rgb"].sum() + out["rgb_coarse"].sum()).backward()
    for p in [*coarse.parameters(), *fine.parameters()]:
        assert p.grad is None or torch.isfinite(p.grad).all()


# ------------------------------------------------------------------ sampling

def bins_and_weights(kind: str, dtype: torch.dtype, n_rays: int = 6, n_bins: int = 12):
    t = stratified_samples(n_rays, n_bins + 2, 2.0, 6.0, perturb=True, generator=torch.Generator().manual_seed(1))
    bins = midpoints(t).to(dtype)  # (R, n_bins + 1)
    w = torch.zeros(n_rays, n_bins, dtype=dtype)
    if kind == "zero":
        pass
    elif kind.startswith("onehot"):
        w[:, {"onehot_first": 0, "onehot_mid": 5, "onehot_last": n_bins - 1}[kind]] = 1.0
    elif kind == "tiny":
        w[:] = 1e-30
    elif kind == "subnormal":
        w[:] = 1e-45
    elif kind == "nonfinite":
        w[:, 0], w[:, 3], w[:, 7] = NAN, INF, 1.0
    elif kind == "mixed":
        w = torch.rand(n_rays, n_bins, generator=torch.Generator().manual_seed(2), dtype=dtype)
        w[0], w[1] = 0.0, 1e-30
        w[2, 4] = 1.0
    return bins, w


def support(kind: str, n_bins: int = 12) -> int | None:
    return {"onehot_first": 0, "onehot_mid": 5, "onehot_last": n_bins - 1}.get(kind)


def check_samples(samples: torch.Tensor, bins: torch.Tensor, n: int) -> None:
    assert samples.shape == (bins.shape[0], n) and samples.dtype == torch.float32
    assert torch.isfinite(samples).all()
    assert (samples[:, 1:] >= samples[:, :-1]).all()
    b = bins.float()
    assert ((samples >= b[:, :1]) & (samples <= b[:, -1:])).all()


KINDS = ["zero", "onehot_first", "onehot_mid", "onehot_last", "tiny", "subnormal", "nonfinite", "mixed"]


@pytest.mark.parametrize("mode", MODES)
@pytest.mark.parametrize("kind", KINDS)
@pytest.mark.parametrize("deterministic", [True, False])
def test_pdf_samples_from_degenerate_weights(mode, kind, deterministic):
    bins, w = bins_and_weights(kind, dtype_of(mode))
    with region(mode):
        samples = pdf_samples(bins, w, 32, deterministic=deterministic, generator=torch.Generator().manual_seed(3))
    check_samples(samples, bins, 32)
    k = support(kind)
    if k is not None:  # all mass in one bin: every sample in it
        b = bins.float()
        assert ((samples >= b[:, k : k + 1]) & (samples <= b[:, k + 1 : k + 2])).all()
    if kind in ("zero", "tiny", "subnormal") and deterministic:
        # zero and too-small-to-normalise fall back to uniform; 1e-30 normalises to uniform
        uniform = pdf_samples(bins, torch.ones_like(w), 32, deterministic=True)
        torch.testing.assert_close(samples, uniform)


@pytest.mark.parametrize("u", [0.0, 1.0, 1.0 - 2.0**-24, 2.0**-24])
@pytest.mark.parametrize("kind", KINDS)
def test_pdf_samples_with_u_exactly_at_the_ends(monkeypatch, u, kind):
    # pdf_samples draws u with torch.rand(..., generator=...) (random mode); force it to an edge value
    real_rand = torch.rand
    calls = []

    def edge_rand(*size, generator=None, device=None, dtype=None, **kw):
        calls.append(size)
        return torch.full(real_rand(*size, generator=generator, device=device).shape, u,
                          dtype=dtype or torch.float32, device=device)

    monkeypatch.setattr(torch, "rand", edge_rand)
    bins, w = bins_and_weights(kind, torch.float32)
    samples = pdf_samples(bins, w, 16, deterministic=False, generator=torch.Generator().manual_seed(0))
    assert calls, "pdf_samples no longer draws u with torch.rand: update this test"
    check_samples(samples, bins, 16)
    if kind == "zero":  # uniform over the bins: u = 0 / 1 are the ends of the range
        if u == 0.0:
            torch.testing.assert_close(samples, bins[:, :1].expand_as(samples))
        if u == 1.0:
            torch.testing.assert_close(samples, bins[:, -1:].expand_as(samples))
    k = support(kind)
    if k is not None and u < 1.0:  # inside the one bin that has mass (u = 1 exactly has measure zero)
        assert ((samples >= bins[:, k : k + 1]) & (samples <= bins[:, k + 1 : k + 2])).all()


@pytest.mark.parametrize("mode", MODES)
def test_pdf_samples_detach_weights_and_bins(mode):
    sigma = torch.rand(4, 10, dtype=dtype_of(mode), requires_grad=True)
    t = torch.linspace(2, 6, 10, dtype=dtype_of(mode)).expand(4, 10).clone().requires_grad_()
    with region(mode):
        weights = composite(None, sigma, t)["weights"]
        assert weights.requires_grad
        samples = pdf_samples(midpoints(t), weights[:, 1:-1], 16, generator=torch.Generator().manual_seed(0))
    assert samples.grad_fn is None and not samples.requires_grad
    check_samples(samples, midpoints(t).detach(), 16)


def stratified_bins(near, far, n):
    """Bin edges computed with the same float32 operations as the sampler (offset 0 and 1)."""
    edges = torch.arange(n + 1, dtype=torch.float32)
    return near + (far - near) * (edges / n)


@pytest.mark.parametrize("mode", MODES)
@pytest.mark.parametrize("offset", ["random", 0.0, 1.0 - 2.0**-24])
@pytest.mark.parametrize(("near", "far"), [(2.0, 6.0), (0.0, 1e-3), (1e3, 1e3 + 1.0), (2.0, 2.0)])
def test_stratified_samples_stay_in_their_bins(monkeypatch, mode, offset, near, far):
    n_rays, n = 64, 16
    if offset != "random":
        real_rand = torch.rand
        monkeypatch.setattr(torch, "rand", lambda *size, generator=None, device=None, **kw:
                            torch.full(real_rand(*size, generator=generator).shape, offset, device=device))
    near_t = torch.full((n_rays, 1), near, dtype=torch.float32)
    far_t = torch.full((n_rays, 1), far, dtype=torch.float32)
    for a, b in ((near, far), (near_t, far_t)):
        with region(mode):
            t = stratified_samples(n_rays, n, a, b, perturb=True, generator=torch.Generator().manual_seed(0))
        assert t.shape == (n_rays, n) and t.dtype == torch.float32 and torch.isfinite(t).all()
        edges = stratified_bins(torch.tensor(near, dtype=torch.float32), torch.tensor(far, dtype=torch.float32), n)
        assert ((t >= edges[:-1]) & (t <= edges[1:])).all()
        assert (t[:, 1:] >= t[:, :-1]).all()
        assert ((t >= near_t) & (t <= far_t)).all()


# ------------------------------------------------------------------ encoding

@pytest.mark.parametrize("mode", MODES)
@pytest.mark.parametrize("scale", [1.0, 4.0, 1e3])
def test_encoding_high_frequency_of_large_coordinates(mode, scale):
    n_freqs = 10  # highest frequency 2^9: arguments up to ~5e5 for coordinates of 1e3
    gen = torch.Generator().manual_seed(0)
    x = ((torch.rand(256, 3, generator=gen, dtype=torch.float64) * 2 - 1) * scale).to(dtype_of(mode))
    x[0] = scale
    x[1] = -scale
    with region(mode):
        enc = frequency_encode(x, n_freqs)
    assert enc.shape == (256, 3 * (1 + 2 * n_freqs))
    assert enc.dtype == (torch.float64 if mode == "float64" else torch.float32)
    assert torch.isfinite(enc).all()
    reference = frequency_encode(x.double(), n_freqs)  # float64 path, from the same (exact) coordinates
    k = torch.arange(n_freqs, dtype=torch.float64)
    scaled = (x.double()[:, None, :] * 2.0 ** k[:, None]).flatten(1)
    torch.testing.assert_close(reference, torch.cat([x.double(), scaled.sin(), scaled.cos()], dim=-1))
    atol = 1e-12 if mode == "float64" else 1e-6  # float32 precision of a value in [-1, 1]
    torch.testing.assert_close(enc.double(), reference, rtol=0, atol=atol)
    # an encoded bf16 coordinate is still encoded in float32 (of its bf16 value)
    with region(mode):
        enc_bf16 = frequency_encode(x.to(torch.bfloat16), n_freqs)
    assert enc_bf16.dtype == torch.float32
    torch.testing.assert_close(enc_bf16, frequency_encode(x.to(torch.bfloat16).float(), n_freqs), rtol=0, atol=0)


# ------------------------------------------------------------------ property tests

sigma_values = st.one_of(
    st.just(0.0),
    st.sampled_from([1e-45, 1e-30, 1e-6, 1e8, MAX_DENSITY, 1e20, INF]),
    st.floats(0.0, 10.0, width=32),
    st.floats(0.0, 2.0**40, width=32),
)
unit = st.floats(0.0, 1.0, width=32)


@st.composite
def rays(draw):
    n = draw(st.integers(1, 12))
    sigma = draw(st.lists(sigma_values, min_size=n, max_size=n))
    t0 = draw(st.floats(0.0, 100.0, width=32))
    gaps = draw(st.lists(st.one_of(st.just(0.0), st.floats(0.0, 5.0, width=32)), min_size=n - 1, max_size=n - 1))
    t = [t0]
    for g in gaps:
        t.append(t[-1] + g)
    colours = draw(st.lists(unit, min_size=3 * n, max_size=3 * n))
    background = draw(st.one_of(st.none(), st.lists(unit, min_size=3, max_size=3)))
    last_delta = draw(st.sampled_from([LAST_DELTA, 1.0, 1e-3]))
    return sigma, t, colours, background, last_delta


@pytest.mark.parametrize("mode", COMPOSITE_MODES)
@settings(max_examples=100, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(ray=rays())
def test_composite_properties(mode, ray):
    sigma, t, colours, background, last_delta = ray
    n = len(sigma)
    t_tensor = torch.tensor([t], dtype=torch.float64).to(dtype_of(mode))
    if mode != "float64":  # float32 rounding must keep the depths sorted
        t_tensor = torch.cummax(t_tensor, dim=-1).values
    out = check_composite(mode, torch.tensor([sigma], dtype=torch.float64), t_tensor,
                          rgb=torch.tensor(colours, dtype=torch.float64).reshape(1, n, 3),
                          background=background, last_delta=last_delta)
    assert (out["rgb"] >= 0).all() and (out["rgb"] <= 1).all(), out["rgb"]
    if float(out["opacity"][0]) > 0:
        assert t_tensor[0, 0] <= out["depth"][0] <= t_tensor[0, -1]


# ------------------------------------------------------------------ gradcheck (float64)

@pytest.mark.parametrize("last_delta", [LAST_DELTA, 0.7])
def test_gradcheck_composite(last_delta):
    gen = torch.Generator().manual_seed(0)
    rgb = torch.rand(3, 6, 3, generator=gen, dtype=torch.float64, requires_grad=True)
    sigma = (0.1 + 2 * torch.rand(3, 6, generator=gen, dtype=torch.float64)).requires_grad_()
    t = torch.sort(2 + 4 * torch.rand(3, 6, generator=gen, dtype=torch.float64), dim=-1).values
    background = torch.tensor([0.2, 0.4, 0.6], dtype=torch.float64)

    def fn(rgb, sigma):
        out = composite(rgb, sigma, t, background, last_delta=last_delta)
        return out["rgb"], out["depth"], out["opacity"], out["weights"]

    assert fn(rgb, sigma)[0].dtype == torch.float64
    assert torch.autograd.gradcheck(fn, (rgb, sigma), eps=1e-6, atol=1e-7, rtol=1e-5)


def tiny_field() -> NeRFField:
    torch.manual_seed(0)
    return NeRFField(depth=2, width=12, skips=[1], pos_freqs=3, dir_freqs=2, use_viewdirs=True,
                     density_activation="softplus", density_bias=0.3).double()


def field_render(field, origins, directions, t, params=None):
    """Sampling-free rendering: the field at fixed depths, composited."""
    positions = origins[:, None, :] + directions[:, None, :] * t[..., None]
    if params is None:
        rgb, sigma = field(positions, directions)
    else:
        rgb, sigma = torch.func.functional_call(field, params, (positions, directions))
    out = composite(rgb, sigma, t, torch.ones(3, dtype=torch.float64), last_delta=0.5)
    return out["rgb"], out["depth"], out["opacity"]


def test_gradcheck_sampling_free_rendering():
    field = tiny_field()
    gen = torch.Generator().manual_seed(1)
    origins = (torch.randn(3, 3, generator=gen, dtype=torch.float64) * 0.2).requires_grad_()
    directions = torch.nn.functional.normalize(torch.randn(3, 3, generator=gen, dtype=torch.float64), dim=-1)
    directions.requires_grad_()
    t = torch.linspace(0.5, 2.5, 6, dtype=torch.float64).expand(3, 6)
    assert field_render(field, origins, directions, t)[0].dtype == torch.float64
    assert torch.autograd.gradcheck(lambda o, d: field_render(field, o, d, t), (origins, directions),
                                    eps=1e-6, atol=1e-6, rtol=1e-4)
    # and w.r.t. a few parameters (density head and colour head)
    names = ["density_head.weight", "density_head.bias", "rgb_head.bias"]
    params = {k: v.detach().clone().requires_grad_() for k, v in field.named_parameters() if k in names}
    o, d = origins.detach(), directions.detach()
    assert torch.autograd.gradcheck(
        lambda *p: field_render(field, o, d, t, dict(zip(params, p))), tuple(params.values()),
        eps=1e-6, atol=1e-6, rtol=1e-4)


def test_float64_field_returns_float64():
    rgb, sigma = tiny_field()(torch.rand(2, 4, 3, dtype=torch.float64), torch.rand(2, 3, dtype=torch.float64))
    assert rgb.dtype == torch.float64 and sigma.dtype == torch.float64


# ------------------------------------------------------------------ training under bf16-mixed

#: 300 steps of model=small; samples and batch shrunk (from 32+32 samples, 1024 rays) to keep both runs ~25 s.
TRAIN_OVERRIDES = ["model=small", "trainer.max_steps=300", "trainer.val_check_interval=1000",
                   "system.turntable_frames=0", "data.test_views=1", "data.val_views=1", "trainer.log_every_n_steps=10",
                   "seed=0", "model.n_coarse=16", "model.n_fine=16", "data.batch_size=256"]


def logged_losses(output_dir: Path) -> dict[int, float]:
    with open(output_dir / "logs" / "metrics.csv", newline="") as f:
        return {int(r["step"]): float(r["train/loss"]) for r in csv.DictReader(f) if r.get("train/loss")}


@pytest.mark.slow  # two 300-step runs (27 s on a 2-core AMD EPYC; 193 s where bf16 is emulated)
def test_bf16_mixed_training_is_finite_and_tracks_float32(tmp_path, scene_cache):
    from nerf_lab.training.run import train

    curves, seconds = {}, {}
    for precision in ("32-true", "bf16-mixed"):
        cfg = compose_train([*TRAIN_OVERRIDES, f"paths.cache_dir={scene_cache}", f"trainer.precision={precision}"],
                            tmp_path / precision)
        start = time.perf_counter()
        _, objects = train(cfg)  # raises FloatingPointError on a non-finite loss
        seconds[precision] = time.perf_counter() - start
        assert objects["trainer"].global_step == 300
        curves[precision] = logged_losses(tmp_path / precision)
    print(f"train seconds: {seconds}")
    assert curves["32-true"].keys() == curves["bf16-mixed"].keys() and len(curves["32-true"]) == 30
    for losses in curves.values():
        assert all(math.isfinite(v) for v in losses.values())
    for window in range(0, 300, 50):
        mean = {p: sum(v for s, v in c.items() if window <= s < window + 50) / 5 for p, c in curves.items()}
        print(f"steps {window}-{window + 49}: mean train/loss {mean}")
        assert abs(mean["bf16-mixed"] - mean["32-true"]) <= 0.05 * mean["32-true"], (window, mean)
    # and it learned something
    first, last = (sum(v for s, v in curves["32-true"].items() if lo <= s < lo + 50) for lo in (0, 250))
    assert last < first


def nudge_parameters_one_ulp(module: torch.nn.Module, seed: int) -> None:
    """Move every parameter one float32 ulp up or down (random sign): a rounding-level change of the start."""
    gen = torch.Generator().manual_seed(seed)
    with torch.no_grad():
        for p in module.parameters():
            sign = torch.randint(0, 2, p.shape, generator=gen).to(p.dtype) * 2 - 1
            p.copy_(torch.nextafter(p, p + sign * torch.inf))


@pytest.mark.slow
@pytest.mark.skipif(not cpu_has_bf16(), reason="no oneDNN bf16 kernels on this CPU (AVX2 only): 500 emulated bf16 "
                    "steps of the preset would take over an hour, and precision=auto trains in float32 here")
def test_bf16_mixed_default_preset_500_steps_matches_float32(tmp_path, scene_cache, monkeypatch):
    """The default preset on the default scene, 500 steps, bf16-mixed against float32 (same seed, same ray
    batches): test PSNR within 0.3 dB, and the loss curve's 100-step window means within 2% of float32's.

    "float32's curve" is the median of three float32 runs: as started, and with every initial parameter moved
    by one ulp (two draws). One run alone is not a reference to 2%: the three float32 runs themselves part
    by up to 7% in one window (steps 300-399, measured), as 500 steps of Adam amplify rounding-level
    differences; bf16-mixed stayed within 2% of their median in every window in both runs measured (max
    +1.84%), and the test allows it the float32 runs' own envelope plus 2% where that is wider (docs/testing.md:
    Tests)."""
    from nerf_lab.training.run import train
    from nerf_lab.training.system import NeRFSystem

    # precrop cut to 100 steps: with the default 500 the whole test would train on the image centre only
    overrides = ["trainer.max_steps=500", "data.precrop_steps=100", "trainer.val_check_interval=1000", "system.turntable_frames=0",
                 "system.model.lpips_nets=[]", "data.test_views=5", "trainer.log_every_n_steps=1", "seed=0"]
    configure_model = NeRFSystem.configure_model
    runs = {"32-true": ("32-true", None), "32-true ulp 1": ("32-true", 1), "32-true ulp 2": ("32-true", 2),
            "bf16-mixed": ("bf16-mixed", None)}
    curves, psnr = {}, {}
    for name, (precision, nudge_seed) in runs.items():
        def configure_then_nudge(self, nudge_seed=nudge_seed):
            configure_model(self)
            if nudge_seed is not None:
                nudge_parameters_one_ulp(self, nudge_seed)

        monkeypatch.setattr(NeRFSystem, "configure_model", configure_then_nudge)
        output_dir = tmp_path / name.replace(" ", "_")
        cfg = compose_train([*overrides, f"paths.cache_dir={scene_cache}", f"trainer.precision={precision}"], output_dir)
        metrics, _ = train(cfg)
        curves[name], psnr[name] = logged_losses(output_dir), metrics["quality"]["test"]["psnr"]
    print(f"test PSNR: {psnr}")
    assert all(len(curve) == 500 for curve in curves.values())
    assert curves["32-true ulp 1"] != curves["32-true"]  # the nudge did change the run
    float32_runs = [name for name in runs if name.startswith("32-true")]
    for window in range(0, 500, 100):
        mean = {name: sum(v for s, v in c.items() if window <= s < window + 100) / 100 for name, c in curves.items()}
        reference = statistics.median(mean[name] for name in float32_runs)
        spread = [mean[name] / reference - 1.0 for name in float32_runs]
        gap = mean["bf16-mixed"] / reference - 1.0
        print(f"steps {window}-{window + 99}: bf16 gap {gap:+.2%}, float32 runs {min(spread):+.2%} .. {max(spread):+.2%}")
        # measured within 2% of the median in every window (max +1.84%, two runs; bf16-mixed's oneDNN kernels
        # are not bitwise reproducible run to run); where the float32 runs themselves part by more, within 2%
        # of their envelope
        assert abs(gap) <= 0.02 or min(spread) - 0.02 <= gap <= max(spread) + 0.02, (window, mean)
    whole = {name: sum(c.values()) / len(c) for name, c in curves.items()}
    assert abs(whole["bf16-mixed"] / statistics.median(whole[n] for n in float32_runs) - 1.0) <= 0.02, whole
    assert abs(psnr["bf16-mixed"] - psnr["32-true"]) <= 0.3, psnr
    assert psnr["32-true"] > 20.0  # and it learned the scene
