"""mvtrack: multi-view 4D capture, from calibrated videos to one tracked mesh of fixed topology.

The library lives in the sub-packages (docs/api.md): ``mvtrack.recon`` (cameras, scenes,
segmentation, visual hulls), ``mvtrack.track`` (the mesh tracker), ``mvtrack.eval`` (silhouette
error, ground-truth metrics), ``mvtrack.data_synth`` (synthetic scenes), ``mvtrack.geometry``
(shared primitives); this package itself is the command line and the run directory.
"""

__version__ = "0.1.0"

__all__ = ["__version__"]
