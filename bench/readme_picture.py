"""Render docs/img/result.png for the README from a finished run (default: ``make demo``'s).

Three panels for one camera and frame: the input video frame, the frame's visual hull, and the
tracked mesh coloured from the videos (``RUN/export/colour.npz``, written by ``mvtrack export``),
each drawn with the project's rasteriser (flat grey / vertex colours, lit by the viewing angle)
and cropped to the subject.

Usage: ``python bench/readme_picture.py [RUN] [--camera cam01] [--frame 15] [--out docs/img/result.png]``

The committed picture: ``mvtrack demo demo640 --resolution 640x480`` (30 frames, 8 cameras),
``mvtrack export demo640/run``, then ``python bench/readme_picture.py demo640/run``.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np
from mvtrack.eval.io import resolve_scene
from mvtrack.geometry import vertex_normals
from mvtrack.recon.fileio import write_png
from mvtrack.recon.layout import RunLayout
from mvtrack.recon.meshio import read_mesh
from mvtrack.recon.raster import rasterize
from mvtrack.recon.scene import Scene

from mvtrack.exports import load_run_sequence, run_colour


def draw(cam, vertices, faces, colours, background):
    """Vertex-coloured mesh over ``background``, shaded by |normal . view| (0.55 .. 1)."""
    fr = rasterize(cam, vertices, faces)
    img = np.full_like(background, 255)
    m = fr.mask
    tri = faces[fr.face[m]]
    rgb = np.einsum("nk,nkc->nc", fr.bary[m], colours[tri])
    n = np.einsum("nk,nkc->nc", fr.bary[m], vertex_normals(vertices, faces)[tri])
    p = np.einsum("nk,nkc->nc", fr.bary[m], vertices[tri])
    view = cam.center - p
    shade = np.abs(np.sum(n * view, axis=1)) / np.linalg.norm(n, axis=1) / np.linalg.norm(view, axis=1)
    img[m] = np.clip(rgb * (0.55 + 0.45 * shade)[:, None], 0, 255).astype(np.uint8)
    return img, m


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("run", nargs="?", default="demo_run/run")
    ap.add_argument("--camera", default="cam01")
    ap.add_argument("--frame", type=int, default=15)
    ap.add_argument("--out", default="docs/img/result.png")
    args = ap.parse_args()
    scene = Scene.open(resolve_scene(args.run, None))
    cam = scene.camera(args.camera)
    seq = load_run_sequence(args.run)
    colour = run_colour(args.run, seq, scene)
    i = int(np.nonzero(seq.frames == args.frame)[0][0])
    frame = scene.frame(cam.name, args.frame)
    hv, hf = read_mesh(RunLayout(args.run).recon_mesh(args.frame))
    hull, hm = draw(cam, hv, hf, np.full((len(hv), 3), 200.0), frame)
    tracked, tm = draw(cam, seq.vertices[i], seq.faces, 255.0 * colour.colours[i], frame)
    rows, cols = np.nonzero(hm | tm)
    pad = 12
    r0, r1 = max(rows.min() - pad, 0), min(rows.max() + pad, cam.height)
    c0, c1 = max(cols.min() - pad, 0), min(cols.max() + pad, cam.width)
    panels = [p[r0:r1, c0:c1] for p in (frame, hull, tracked)]
    gap = np.full((r1 - r0, 4, 3), 255, np.uint8)
    out = np.concatenate([panels[0], gap, panels[1], gap, panels[2]], axis=1)
    Path(args.out).parent.mkdir(parents=True, exist_ok=True)
    write_png(args.out, out)
    print(f"wrote {args.out} ({out.shape[1]}x{out.shape[0]})")


if __name__ == "__main__":
    main()
