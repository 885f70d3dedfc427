"""The suite's version: `trajset-bench --version`, `bench.__version__` and the package metadata."""

__version__ = "0.1.0"
