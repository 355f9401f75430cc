"""mvtrack: multi-view 4D capture, from calibrated videos to one tracked mesh of fixed topology."""

__version__ = "0.1.0"
