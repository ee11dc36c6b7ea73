# Oracle mapper: planners see the ground-truth (next-step) coverage maps.
name: oracle  # oracle | dmp (learned map predictor, conf/mapper/dmp.yaml)
