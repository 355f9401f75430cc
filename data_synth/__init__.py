"""Synthetic scenes with ground truth: animated meshes (``make_scene``), camera rigs, rendering
and degradations, written as a scene directory (``write_scene``) that ``mvtrack`` reads."""

from mvtrack.data_synth.degrade import Degradations, parse_degradations
from mvtrack.data_synth.rigs import dome_rig, ring_rig
from mvtrack.data_synth.scenes import SCENES, SceneTruth, make_scene, scene_from_sequence
from mvtrack.data_synth.writer import write_scene

__all__ = [
    "SCENES",
    "SceneTruth",
    "make_scene",
    "scene_from_sequence",
    "ring_rig",
    "dome_rig",
    "Degradations",
    "parse_degradations",
    "write_scene",
]
