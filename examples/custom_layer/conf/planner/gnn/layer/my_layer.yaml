# A user-written graph layer for D2CoPlan's GNN (examples/custom_layer/my_layer.py).
# Hydra builds a functools.partial; D2CoPlan calls it as layer(in_channels, out_channels).
_target_: my_layer.MyLayer  # import path; needs examples/custom_layer on PYTHONPATH
_partial_: true  # D2CoPlan supplies in_channels/out_channels per layer
bias: true  # learn an additive bias in the skip branch
