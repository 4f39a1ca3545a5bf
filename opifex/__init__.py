"""opifex: a JAX geometry framework for scientific machine learning."""

__version__ = "0.1.0"
