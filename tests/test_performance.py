"""The performance levers keep the maths and do what they claim: the allocator setting stops page-faulting
freed blocks, the fields build no copy-on-backward nodes, compiled fields keep their checkpoints."""

from __future__ import annotations

import os
import subprocess
import sys

import lightning.pytorch as pl
import pytest
import torch

from nerf_lab.engine import fused as fused_module
from nerf_lab.training.allocator import keep_freed_memory
from nerf_lab.engine.device import cpu_has_bf16
from nerf_lab.engine.fields import NeRFField
from nerf_lab.engine.fused import fused_kernel_available, linear_relu

PAGE_FAULTS = """
import resource, sys, torch
from nerf_lab.training.allocator import keep_freed_memory
from nerf_lab.engine.fields import NeRFField
applied = keep_freed_memory() if sys.argv[1] == "on" else None
torch.manual_seed(0)
field = NeRFField(depth=3, width=128, skips=[], pos_freqs=8, dir_freqs=4, use_viewdirs=False)
positions, directions = torch.rand(256, 64, 3), torch.nn.functional.normalize(torch.rand(256, 3), dim=-1)
def step():  # the preset's fine field on one micro-batch, forward and backward
    rgb, sigma = field(positions, directions)
    (rgb.sum() + sigma.sum()).backward()
step(); step()
before = resource.getrusage(resource.RUSAGE_SELF).ru_minflt
for _ in range(16):
    step()
print(applied, resource.getrusage(resource.RUSAGE_SELF).ru_minflt - before)
"""


def script_output(script: str, argument: str) -> tuple[str, float]:
    """Run ``script`` in a fresh Python with one argument; its two printed words: a flag and a number."""
    done = subprocess.run([sys.executable, "-c", script, argument], capture_output=True, text=True, timeout=120)
    assert done.returncode == 0, done.stderr
    flag, number = done.stdout.split()
    return flag, float(number)


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="glibc malloc settings")
def test_keep_freed_memory_stops_refaulting_freed_blocks():
    applied, tuned = script_output(PAGE_FAULTS, "on")
    _, untuned = script_output(PAGE_FAULTS, "off")
    assert applied == "True"
    # untuned, freed activation blocks go back to the OS and are faulted in again (38k-112k faults over the
    # 16 steps here); tuned, they are reused (4k-8k)
    assert untuned > 4096, untuned
    assert tuned * 2 < untuned, (tuned, untuned)


RETURN_FREED = """
import sys, torch
from nerf_lab.training.allocator import keep_freed_memory, return_freed_memory
def rss_mb():
    return next(int(l.split()[1]) for l in open("/proc/self/status") if l.startswith("VmRSS:")) / 1024
keep_freed_memory()
blocks = [torch.ones(2**20) for _ in range(256)]  # 1 GiB of 4 MiB blocks from the heap, each page touched
del blocks
kept = rss_mb()
released = return_freed_memory() if sys.argv[1] == "on" else None
print(released, kept - rss_mb())
"""


def test_return_freed_memory_gives_the_kept_blocks_back():
    released, dropped = script_output(RETURN_FREED, "on")
    _, untouched = script_output(RETURN_FREED, "off")
    assert released == "True"
    assert untouched < 64, untouched  # kept: what keep_freed_memory is for
    assert dropped > 512, dropped  # most of the 1 GiB goes back to the OS


def test_keep_freed_memory_refuses_values_glibc_would_reject():
    with pytest.raises(ValueError, match="mmap_threshold_mb"):
        keep_freed_memory(mmap_threshold_mb=64)
    with pytest.raises(ValueError):
        keep_freed_memory(trim_threshold_mb=0)


def graph_node_names(tensor: torch.Tensor) -> set[str]:
    names, seen, stack = set(), set(), [tensor.grad_fn]
    while stack:
        node = stack.pop()
        if node is None or node in seen:
            continue
        seen.add(node)
        names.add(type(node).__name__)
        stack.extend(next_fn for next_fn, _ in node.next_functions)
    return names


@pytest.mark.parametrize("use_viewdirs", [True, False])
def test_field_backward_has_no_copy_slices(use_viewdirs):
    """An in-place ReLU on a view (a linear layer's 3-D output) makes autograd copy and zero-fill the whole
    gradient in backward (CopySlices); the field runs on 2-D matrices so that never happens."""
    field = NeRFField(depth=4, width=32, skips=[2], pos_freqs=3, dir_freqs=2, use_viewdirs=use_viewdirs)
    rgb, sigma = field(torch.rand(5, 7, 3), torch.nn.functional.normalize(torch.rand(5, 3), dim=-1))
    assert rgb.shape == (5, 7, 3) and sigma.shape == (5, 7)
    names = graph_node_names(rgb.sum() + sigma.sum())
    assert "AddmmBackward0" in names and "ReluBackward0" in names  # the walk does see the MLP
    assert "_LinearReLUBackward" in names or not fused_kernel_available()
    assert "CopySlices" not in names
    assert field.density(torch.rand(5, 7, 3)).shape == (5, 7)


def test_compile_fields_is_opt_in_and_keeps_parameter_names(tiny_cfg):
    import hydra

    from nerf_lab.training.run import derive_settings

    tiny_cfg = derive_settings(tiny_cfg)

    plain = hydra.utils.instantiate(tiny_cfg.system)
    plain.configure_model()
    assert plain.model.fine_field._compiled_call_impl is None
    tiny_cfg.system.compile_fields = True
    compiled = hydra.utils.instantiate(tiny_cfg.system)
    compiled.configure_model()
    assert compiled.model.fine_field._compiled_call_impl is not None
    assert compiled.model.coarse_field._compiled_call_impl is not None
    assert list(compiled.state_dict()) == list(plain.state_dict())


@pytest.mark.slow
def test_compiled_fields_train_and_match_eager(tiny_cfg, tmp_path):
    from nerf_lab.training.run import train

    results = {}
    for compiled in (False, True):
        tiny_cfg.system.compile_fields = compiled
        tiny_cfg.paths.output_dir = str(tmp_path / str(compiled))
        tiny_cfg.trainer.precision = "32-true"
        metrics, _ = train(tiny_cfg)
        results[compiled] = metrics["quality"]["test"]["psnr"]
    assert results[True] == pytest.approx(results[False], abs=0.05)


needs_fused_kernel = pytest.mark.skipif(not fused_kernel_available(), reason="this torch build has no oneDNN")
needs_bf16_kernels = pytest.mark.skipif(not cpu_has_bf16(), reason="this CPU has no oneDNN bf16 kernels (AVX2 only)")


def _field_pair(**kwargs) -> tuple[NeRFField, NeRFField]:
    torch.manual_seed(0)
    fused = NeRFField(depth=4, width=48, skips=[2], pos_freqs=4, dir_freqs=2, **kwargs)
    plain = NeRFField(depth=4, width=48, skips=[2], pos_freqs=4, dir_freqs=2, fuse_linear_relu=False, **kwargs)
    plain.load_state_dict(fused.state_dict())
    return fused, plain


def _outputs_and_grads(field, positions, directions, autocast: bool):
    field.zero_grad()
    with torch.autocast("cpu", dtype=torch.bfloat16, enabled=autocast):
        rgb, sigma = field(positions, directions)
        loss = (rgb - 0.3).square().mean() + sigma.mean()
    names = graph_node_names(loss)
    loss.backward()
    return rgb, sigma, {n: p.grad.clone() for n, p in field.named_parameters()}, names


@needs_fused_kernel
@pytest.mark.parametrize("autocast, tol", [(False, 1e-5),
                                           pytest.param(True, 2e-2, marks=needs_bf16_kernels)])
def test_fused_linear_relu_is_the_same_function_and_gradient(autocast, tol):
    fused, plain = _field_pair(use_viewdirs=True)
    positions, directions = torch.randn(6, 10, 3), torch.nn.functional.normalize(torch.randn(6, 3), dim=-1)
    rgb_f, sigma_f, grads_f, names_f = _outputs_and_grads(fused, positions, directions, autocast)
    rgb_p, sigma_p, grads_p, names_p = _outputs_and_grads(plain, positions, directions, autocast)
    assert "_LinearReLUBackward" in names_f and "_LinearReLUBackward" not in names_p
    torch.testing.assert_close(rgb_f, rgb_p, rtol=tol, atol=tol)
    torch.testing.assert_close(sigma_f, sigma_p, rtol=tol, atol=tol)
    for name, grad in grads_p.items():
        # parameter gradients come back in the parameters' own dtype, as with nn.Linear under autocast
        assert grads_f[name].dtype == torch.float32, name
        scale = grad.abs().max().clamp_min(1e-6)
        assert (grads_f[name] - grad).abs().max() <= tol * scale, name


@needs_fused_kernel
def test_linear_relu_gradient_of_its_input_and_dtype_under_autocast():
    layer = torch.nn.Linear(5, 7)
    x = torch.randn(11, 5, requires_grad=True)
    out = linear_relu(x, layer)
    (out * torch.arange(7.0)).sum().backward()
    expected_x = x.detach().clone().requires_grad_()
    (torch.relu(layer(expected_x)) * torch.arange(7.0)).sum().backward()
    torch.testing.assert_close(x.grad, expected_x.grad)
    with torch.autocast("cpu", dtype=torch.bfloat16):
        assert linear_relu(x, layer).dtype == layer(x).dtype == torch.bfloat16


def test_fused_linear_relu_falls_back_where_the_kernel_does_not_apply():
    """float64 (the gradient-check dtype) has no oneDNN kernel: the same field runs the plain layers."""
    fused, plain = _field_pair(use_viewdirs=False)
    fused, plain = fused.double(), plain.double()
    positions = torch.randn(3, 5, 3, dtype=torch.float64)
    directions = torch.nn.functional.normalize(torch.randn(3, 3, dtype=torch.float64), dim=-1)
    rgb_f, sigma_f, _, names = _outputs_and_grads(fused, positions, directions, autocast=False)
    rgb_p, sigma_p, _, _ = _outputs_and_grads(plain, positions, directions, autocast=False)
    assert "_LinearReLUBackward" not in names
    assert torch.equal(rgb_f, rgb_p) and torch.equal(sigma_f, sigma_p)
    layer = torch.nn.Linear(3, 4, bias=False)  # no bias: the plain path as well
    x = torch.randn(2, 3)
    assert torch.equal(linear_relu(x, layer), torch.relu(layer(x)))


def test_bf16_takes_the_plain_layers_on_a_cpu_without_bf16_kernels(monkeypatch):
    """On an AVX2-only CPU oneDNN has no bf16 inner product ("could not create a primitive descriptor"):
    under bf16 autocast the field runs nn.Linear there, and float32 keeps the fused kernel."""
    monkeypatch.setattr(fused_module, "cpu_has_bf16", lambda: False)
    fused, plain = _field_pair(use_viewdirs=True)
    positions, directions = torch.randn(4, 6, 3), torch.nn.functional.normalize(torch.randn(4, 3), dim=-1)
    rgb_f, sigma_f, _, names = _outputs_and_grads(fused, positions, directions, autocast=True)
    rgb_p, sigma_p, _, _ = _outputs_and_grads(plain, positions, directions, autocast=True)
    assert "_LinearReLUBackward" not in names
    assert torch.equal(rgb_f, rgb_p) and torch.equal(sigma_f, sigma_p)
    _, _, _, names_fp32 = _outputs_and_grads(fused, positions, directions, autocast=False)
    assert ("_LinearReLUBackward" in names_fp32) == fused_kernel_available()


def test_adam_takes_the_fused_kernel_and_steps_as_the_plain_one():
    """nerf_lab.training.optim.adam runs torch's fused Adam (one pass per parameter) where it applies: the same
    steps as the default Adam, weight-decay groups included, to float32 rounding."""
    from nerf_lab.training.optim import adam, fusable

    torch.manual_seed(0)
    decayed, table = torch.nn.Parameter(torch.randn(7, 5)), torch.nn.Parameter(torch.randn(50, 4) * 1e-3)
    table.no_weight_decay = True
    twins = [torch.nn.Parameter(p.detach().clone()) for p in (decayed, table)]
    fused = adam([decayed, table], lr=1e-2, betas=(0.9, 0.99), eps=1e-15, weight_decay=1e-2)
    plain = torch.optim.Adam([{"params": [twins[0]], "weight_decay": 1e-2}, {"params": [twins[1]], "weight_decay": 0.0}],
                             lr=1e-2, betas=(0.9, 0.99), eps=1e-15)
    assert all(g["fused"] for g in fused.param_groups) and not plain.param_groups[0]["fused"]
    for step in range(5):
        grads = [torch.randn_like(decayed), torch.randn_like(table) * 10.0 ** -step]
        for p, q, g in zip((decayed, table), twins, grads):
            p.grad, q.grad = g.clone(), g.clone()
        fused.step()
        plain.step()
    for p, q in zip((decayed, table), twins):
        torch.testing.assert_close(p, q, rtol=1e-5, atol=1e-7)
    assert not fusable([torch.nn.Parameter(torch.zeros(2, dtype=torch.float64)).to("meta")])
    assert not fusable([])


#: Runs the fused linear + ReLU forward and backward at 40 matrix shapes, largest first, and prints the RSS growth
#: (MiB) after the first; argv[1]: the capacity to set through cap_onednn_caches, or "none".
PRIMITIVE_SHAPES = r"""
import os, sys
from nerf_lab.training.allocator import ONEDNN_CACHE_VARIABLES, cap_onednn_caches
for name in ONEDNN_CACHE_VARIABLES:
    os.environ.pop(name, None)
applied = len(cap_onednn_caches(None if sys.argv[1] == "none" else int(sys.argv[1]))) == 2
import torch
from nerf_lab.engine.fused import linear_relu
torch.set_num_threads(1)
layers = [torch.nn.Linear(64, 64) for _ in range(3)]
autocast = torch.autocast("cpu", dtype=torch.bfloat16)
rss = lambda: int(open("/proc/self/statm").read().split()[1]) * 4096 / 2**20
start = None
for n in range(16000, 6000, -250):
    h = torch.randn(n, 64)
    with autocast:
        for layer in layers:
            h = linear_relu(h, layer)
    h.float().sum().backward()
    start = start if start is not None else rss()
print(applied, rss() - start)
"""


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="reads /proc/self/statm")
def test_capped_onednn_caches_stop_rss_growing_with_every_new_shape():
    """oneDNN (and ideep above it) keep a kernel, with its scratch memory, per matrix shape: over 40 shapes in bf16
    the capped caches (onednn_cache, set through the environment before oneDNN's first use) grow RSS less."""
    from nerf_lab.engine.fused import fused_kernel_available

    if not (fused_kernel_available() and cpu_has_bf16()):
        pytest.skip("no oneDNN bf16 kernels on this CPU (the growth measured is bf16-mixed training's)")

    applied, capped = script_output(PRIMITIVE_SHAPES, "2")
    _, uncapped = script_output(PRIMITIVE_SHAPES, "none")
    assert applied == "True"
    # here (Intel Xeon, 40 shapes): 6.5 MiB capped against 86 uncapped (43 with oneDNN's primitive cache alone capped)
    assert uncapped > 40, uncapped
    assert capped < 0.4 * uncapped, (capped, uncapped)


def test_the_onednn_caches_are_never_set_over_the_users_own(monkeypatch):
    from nerf_lab.training.allocator import ONEDNN_CACHE_VARIABLES, cap_onednn_caches

    primitive, lru = ONEDNN_CACHE_VARIABLES
    monkeypatch.setenv(primitive, "7")
    monkeypatch.delenv(lru, raising=False)
    assert cap_onednn_caches(128) == [lru] and os.environ[primitive] == "7" and os.environ[lru] == "128"
    monkeypatch.delenv(primitive)
    monkeypatch.delenv(lru)
    assert cap_onednn_caches(None) == [] and primitive not in os.environ
    with pytest.raises(ValueError, match="whole number"):
        cap_onednn_caches(-1)
    assert cap_onednn_caches(64) == [primitive, lru] and os.environ[lru] == "64"


class RaysPerPass(pl.Callback):
    """Records the rays of every training pass (each ``model.get_outputs`` call) of each step."""

    def __init__(self):
        self.steps: list[list[int]] = []

    def on_train_batch_start(self, trainer, pl_module, batch, batch_idx):
        self.steps.append([])
        model = pl_module.model
        if not hasattr(model, "_unwrapped_get_outputs"):
            model._unwrapped_get_outputs = model.get_outputs

            def recorded(origins, directions, *args, **kwargs):
                if torch.is_grad_enabled():
                    self.steps[-1].append(int(origins.shape[0]))
                return model._unwrapped_get_outputs(origins, directions, *args, **kwargs)

            model.get_outputs = recorded


@pytest.mark.parametrize("budget, occupancy", [(None, False), (512, False), (600, True)])
def test_a_pass_holds_at_most_micro_batch_samples(tiny_cfg, budget, occupancy):
    """micro_batch (128 rays) splits a step, fewer rays a pass (a power of two) where its 24 samples a ray
    (8 coarse, then 8 + 8 fine) would go over micro_batch_samples; with an occupancy grid the split follows
    the samples it keeps."""
    from nerf_lab.training.run import train

    tiny_cfg.system.micro_batch_samples = budget
    tiny_cfg.model.occupancy = occupancy
    tiny_cfg.callbacks.rays_per_pass = {"_target_": "test_performance.RaysPerPass"}
    metrics, objects = train(tiny_cfg)
    recorder = next(c for c in objects["trainer"].callbacks if isinstance(c, RaysPerPass))
    system = objects["system"]
    batch = tiny_cfg.data.batch_size
    assert len(recorder.steps) == 5 and all(sum(step) == batch for step in recorder.steps)
    if budget is None:
        assert all(set(step) == {128} for step in recorder.steps)
    elif not occupancy:
        assert all(set(step) == {16} for step in recorder.steps)  # 512 // 24 samples = 21: 16 rays
    else:
        assert set(recorder.steps[0]) == {16}  # before any step: every sample, 600 // 24 = 25: 16 rays
        per_ray = system.last_samples_per_ray
        expected = 128 if 600 / per_ray >= 128 else 1 << (int(600 / per_ray).bit_length() - 1)
        assert set(recorder.steps[-1]) == {expected}


@pytest.mark.parametrize("every, returns", [(2, 2 + 1), (None, 1)])
def test_the_heaps_free_pages_go_back_every_n_steps_and_before_the_test_pass(tiny_cfg, monkeypatch, every, returns):
    """callbacks.freed_memory returns the free pages at steps 2 and 4 of 5 with every_n_steps=2, and once before
    the test pass either way."""
    from nerf_lab.training import allocator
    from nerf_lab.training.run import train

    calls = []
    monkeypatch.setattr(allocator, "return_freed_memory", lambda: calls.append(1) or True)
    tiny_cfg.callbacks.freed_memory.every_n_steps = every
    train(tiny_cfg)
    assert len(calls) == returns
