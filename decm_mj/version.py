"""The package version (one definition; ``decm_mj.__version__`` re-exports it)."""

__version__ = "0.1.0"
