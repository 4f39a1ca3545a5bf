"""Neural networks on opifex geometry (flax.nnx); the only part of opifex that imports flax."""
