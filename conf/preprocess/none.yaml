# No preprocessing: the model trains on the images as they are. preprocess=contrast: conf/preprocess/contrast.yaml.
