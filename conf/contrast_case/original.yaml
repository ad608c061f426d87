# @package preprocess
# The original images: gain 1, bias 0 (the identity, bit for bit: tested).
gain: 1.0
bias: 0.0
bias_scale: 255
