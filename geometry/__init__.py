"""Geometry primitives shared by recon, track, eval and data_synth, each written once.

A leaf package: it imports nothing of ours but ``checks``, so the tracker (which may not depend
on ``recon``) and the reconstruction use the very same normals, edges, rotations and image
sampling. Pure functions on arrays; shapes in the docstrings use the project's symbols
(``V`` vertices, ``F`` faces, ``P`` patches, ``H, W`` image size).
"""

from mvtrack.geometry.image import mask_signed_distance, sample_bilinear
from mvtrack.geometry.mesh import (
    face_areas,
    face_normals,
    graph_laplacian,
    mesh_edges,
    vertex_adjacency,
    vertex_normals,
)
from mvtrack.geometry.rigid import (
    axis_angle_from_rotations,
    nearest_rotation,
    rigid_damping,
    rigid_fits,
    rotations_from_axis_angle,
    skew,
)

__all__ = [
    "vertex_normals",
    "face_normals",
    "face_areas",
    "mesh_edges",
    "vertex_adjacency",
    "graph_laplacian",
    "mask_signed_distance",
    "sample_bilinear",
    "skew",
    "rotations_from_axis_angle",
    "axis_angle_from_rotations",
    "nearest_rotation",
    "rigid_fits",
    "rigid_damping",
]
