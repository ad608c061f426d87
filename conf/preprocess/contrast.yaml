# enhanced = original x gain + bias, on [0, 1] intensities (nerf_lab/data/contrast.py, docs/contrast.md: Contrast):
#   python train.py preprocess=contrast preprocess.gain=1.2 preprocess.bias=0.1
#   python train.py preprocess=contrast preprocess.gain=2 preprocess.bias=1.5 preprocess.bias_scale=255
_target_: nerf_lab.data.contrast.ContrastTransform
gain: 1.0
bias: 0.0
bias_scale: 1.0          # bias is in units of 1/bias_scale: 255 reads it on the 8-bit scale (1.5 -> 1.5/255)
clip: true               # clip the enhanced images to [0, 1]
evaluate_in: original    # original: renders go back through the inverse and meet the untouched test images;
                         # enhanced: renders meet the transformed test images (metrics.json has both)
warn_clipped: 0.01       # warn when more than this fraction of the training images' values clip
