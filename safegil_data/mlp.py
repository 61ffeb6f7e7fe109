"""The safegil_mlp policy's choices, importable without lerobot or torch (the train stage checks flags early)."""

ACTIVATIONS = ("tanh", "relu", "gelu", "elu")
