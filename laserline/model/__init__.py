"""The network, in PyTorch (the only place torch is imported): ResNet encoder, residual-of-
residual decoder with a K-bin head, losses. Install with the [train] extra (torch 2.13.0)."""
