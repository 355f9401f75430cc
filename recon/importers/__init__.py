"""Importers: calibrations and data sets made by others, turned into a scene directory.

One module per format, each with a ``DESCRIPTION`` and a reader ``read_<format>(src) ->
ParsedSource``; ``recon.importers.writer.write_scene`` writes the scene. ``FORMATS`` is the
registry the CLI (``mvtrack import``) lists. Conventions per format: docs/import.md.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from mvtrack.checks import InputError
from mvtrack.recon.importers import colmap, middlebury, nerf, opencv, pmat
from mvtrack.recon.importers.base import ParsedSource
from mvtrack.recon.importers.writer import write_scene

__all__ = ["Format", "FORMATS", "read_source", "import_scene"]


@dataclass(frozen=True)
class Format:
    """A registered import format."""

    name: str
    description: str
    read: Callable[[str | Path], ParsedSource]


FORMATS: dict[str, Format] = {
    f.name: f
    for f in (
        Format("opencv", opencv.DESCRIPTION, opencv.read_opencv),
        Format("pmat", pmat.DESCRIPTION, pmat.read_pmat),
        Format("middlebury", middlebury.DESCRIPTION, middlebury.read_middlebury),
        Format("colmap", colmap.DESCRIPTION, colmap.read_colmap),
        Format("nerf", nerf.DESCRIPTION, nerf.read_nerf),
    )
}


def read_source(fmt: str, src: str | Path) -> ParsedSource:
    """Parse data set ``src`` as format ``fmt`` (a key of ``FORMATS``)."""
    if fmt not in FORMATS:
        raise InputError(f"unknown import format {fmt!r}; known: {', '.join(FORMATS)}")
    return FORMATS[fmt].read(src)


def import_scene(
    fmt: str, src: str | Path, scene_dir: str | Path, **options: Any
) -> dict[str, Any]:
    """Read ``src`` as ``fmt`` and write scene directory ``scene_dir``.

    ``options`` are ``write_scene``'s keyword options (``units``, ``masks_dir``, ``link``,
    ``video``, ``size``, ``force``, ``progress``). Returns what ``write_scene`` returns.
    """
    return write_scene(read_source(fmt, src), scene_dir, **options)
