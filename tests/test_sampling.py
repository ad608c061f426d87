import torch

from nerf_lab.engine.sampling import midpoints, pdf_samples, stratified_samples


def test_stratified_samples_in_range_sorted_and_in_their_bins():
    t = stratified_samples(500, 16, 2.0, 6.0, perturb=True, generator=torch.Generator().manual_seed(0))
    assert t.shape == (500, 16)
    assert bool((t >= 2.0).all() and (t <= 6.0).all())
    assert bool((t[:, 1:] >= t[:, :-1]).all())
    bin_index = ((t - 2.0) / 4.0 * 16).floor().clamp(max=15)
    torch.testing.assert_close(bin_index, torch.arange(16.0).expand(500, 16))
    centres = stratified_samples(1, 4, 0.0, 1.0, perturb=False)
    torch.testing.assert_close(centres, torch.tensor([[0.125, 0.375, 0.625, 0.875]]))


def test_importance_samples_in_range_sorted_and_follow_the_weights():
    gen = torch.Generator().manual_seed(0)
    t = stratified_samples(200, 32, 2.0, 6.0, perturb=True, generator=gen)
    bins = midpoints(t)
    weights = torch.zeros(200, 30)
    weights[:, 10] = 1.0  # all mass in one bin
    fine = pdf_samples(bins, weights, 64, generator=gen)
    assert bool((fine[:, 1:] >= fine[:, :-1]).all())
    assert bool((fine >= bins[:, :1]).all() and (fine <= bins[:, -1:]).all())
    assert bool(((fine >= bins[:, 10:11]) & (fine <= bins[:, 11:12])).all())
