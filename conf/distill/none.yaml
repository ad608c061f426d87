# No distillation: the run trains on its ground truth alone. distill=teacher distill.teacher=RUN learns from a
# saved run instead (conf/distill/teacher.yaml).
