"""Neural operators built on opifex geometry (flax.nnx)."""
