# @package preprocess
# The seed report's Table 4 row: gain 0.6, bias 1.5 on the 8-bit scale.
gain: 0.6
bias: 1.5
bias_scale: 255
