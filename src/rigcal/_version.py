"""rigcal's version (one place; the package, results and reports read it from here)."""

__version__ = "0.1.0"
