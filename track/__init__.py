"""The probabilistic patch-based EM mesh tracker (Cagniart, Boyer, Ilic, ECCV 2010).

Pure arrays in, arrays out: knows nothing of cameras or files. Entry points:
``SequenceTracker`` (a whole sequence: reference frame, order, guards and recovery, refinement,
surface detail; ``step`` one frame at a time, its ``SequenceState`` saved and resumed),
``run_frames`` (the track stage's loop: a ``SequenceTracker`` over every frame, pipelined in two
threads, resumed from saved states, timed; ``mvtrack track`` is it with files behind its
callables), ``Tracker`` (the per-frame EM), ``track_sequence`` (the bare EM over frames), ``TrackConfig``,
``Reference`` and the reference builders in ``track.reference``.
"""

from mvtrack.track.anchors import Anchors
from mvtrack.track.config import TrackConfig
from mvtrack.track.deform import Motions
from mvtrack.track.detail import DetailConfig
from mvtrack.track.em import FrameResult, Tracker, track_sequence
from mvtrack.track.mesh import Reference
from mvtrack.track.pipeline import FrameInputs, run_frames
from mvtrack.track.refine import RefineConfig
from mvtrack.track.sequence import (
    FrameOutcome,
    FrameStatus,
    SequenceConfig,
    SequenceState,
    SequenceTracker,
    Silhouettes,
    build_reference,
)

__all__ = ["Anchors", "DetailConfig", "FrameInputs", "FrameOutcome", "FrameResult", "FrameStatus", "Motions",
           "Reference", "RefineConfig", "SequenceConfig", "SequenceState", "SequenceTracker", "Silhouettes",
           "TrackConfig", "Tracker", "build_reference", "run_frames", "track_sequence"]
