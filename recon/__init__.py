"""Calibrated cameras, scene and run directories, segmentation, carving and meshing.

A library user opens a scene (``Scene.open``), segments its frames (``Segmenter``), builds the
scene's voxel grid (``make_grid``) and reconstructs each frame on arrays
(``FrameReconstructor``: what ``mvtrack recon`` computes; ``reconstruct``: one carve and mesh);
``anchor_source`` turns the videos into the tracker's appearance anchors;
``read_mesh``/``write_mesh``, the sequence writers (``write_pc2``, ``write_glb``, ``write_usd``)
and the layouts read and write the files ``mvtrack`` does.
"""

from mvtrack.recon.calibration import read_calibration, write_calibration
from mvtrack.recon.camera import Camera
from mvtrack.recon.config import CarvingConfig, MeshingConfig, SegmentationConfig
from mvtrack.recon.frames import make_grid
from mvtrack.recon.grid import VoxelGrid
from mvtrack.recon.hull import FrameReconstruction, FrameReconstructor, Hull, reconstruct
from mvtrack.recon.layout import FrameStatus, RunLayout, RunRecord, SceneLayout
from mvtrack.recon.meshio import read_mesh, read_points, write_mesh, write_points
from mvtrack.recon.raster import rasterize, silhouette
from mvtrack.recon.scene import Scene
from mvtrack.recon.segment import Segmenter
from mvtrack.recon.sequenceio import write_glb, write_pc2, write_usd
from mvtrack.recon.synthflow import anchor_source

__all__ = [
    "Camera",
    "read_calibration",
    "write_calibration",
    "Scene",
    "SceneLayout",
    "RunLayout",
    "RunRecord",
    "FrameStatus",
    "SegmentationConfig",
    "CarvingConfig",
    "MeshingConfig",
    "Segmenter",
    "VoxelGrid",
    "make_grid",
    "FrameReconstructor",
    "FrameReconstruction",
    "Hull",
    "reconstruct",
    "silhouette",
    "rasterize",
    "anchor_source",
    "read_mesh",
    "write_mesh",
    "read_points",
    "write_points",
    "write_pc2",
    "write_glb",
    "write_usd",
]
