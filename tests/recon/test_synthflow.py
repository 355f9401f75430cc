"""Analysis-by-synthesis targets (recon.synthflow) on a textured sphere that turns in place.

A sphere spinning about its axis keeps its silhouette: a geometry-only tracker sees no motion
and its mesh stays at rest, while the texture (the material points) slides along the surface.
The synthesized-flow targets must say where each vertex's material point really is (the
rotated position's projection); the controls, zero flow and frame-to-frame flow measured at the
unmoved mesh, must not.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from mvtrack.recon.camera import Camera, look_at_rotation
from mvtrack.recon.flow import anchor_arrays
from mvtrack.recon.raster import rasterize, silhouette
from mvtrack.recon.synthflow import FrameTexture, SynthFlowAnchorSource, anchor_source, normalise, synthflow_rows

from tests.recon.rigs import sphere

W = H = 240
CENTER = np.array([0.0, 0.0, 0.8])
RADIUS = 0.4
STEP_DEG = 1.5  # per frame about the world z axis
FRAMES = 4


def _cameras() -> list[Camera]:
    """Three cameras 2.5 m away at -40, 0, +40 degrees, f = 400 px (1 px = 6 mm at the sphere)."""
    k = np.array([[400.0, 0, (W - 1) / 2], [0, 400.0, (H - 1) / 2], [0, 0, 1]])
    cams = []
    for i, a in enumerate(np.radians([-40.0, 0.0, 40.0])):
        eye = CENTER + 2.5 * np.array([np.cos(a), np.sin(a), 0.15])
        r = look_at_rotation(eye, CENTER)
        cams.append(Camera(f"cam{i}", W, H, k, np.zeros(5), r, -r @ eye))
    return cams


def _albedo(x: np.ndarray) -> np.ndarray:
    """A smooth solid texture in the material frame (wavelengths 5-10 cm: 8-16 px)."""
    rng = np.random.default_rng(3)
    out = np.zeros(len(x))
    for _ in range(12):
        k = rng.normal(size=3)
        k *= 2 * np.pi / rng.uniform(0.05, 0.10) / np.linalg.norm(k)
        out += np.sin(x @ k + rng.uniform(0, 2 * np.pi))
    return 0.5 + 0.5 * out / np.sqrt(12 / 2) / 3


def _rot(deg: float) -> np.ndarray:
    a = np.radians(deg)
    return np.array([[np.cos(a), -np.sin(a), 0], [np.sin(a), np.cos(a), 0], [0, 0, 1.0]])


def _render(cam: Camera, verts0: np.ndarray, faces: np.ndarray, deg: float) -> np.ndarray:
    """The sphere turned by ``deg``: grey = albedo(material point) x Lambert shading of a light
    fixed in the world (so shading does not move with the texture); background 20."""
    v = (verts0 - CENTER) @ _rot(deg).T + CENTER
    fr = rasterize(cam, v, faces)
    img = np.full((H, W), 20.0)
    cov = fr.face >= 0
    x0 = np.einsum("ni,nij->nj", fr.bary[cov], verts0[faces[fr.face[cov]]])  # material point
    x = np.einsum("ni,nij->nj", fr.bary[cov], v[faces[fr.face[cov]]])
    n = (x - CENTER) / RADIUS
    light = np.array([0.3, -0.5, 0.8]) / np.linalg.norm([0.3, -0.5, 0.8])
    img[cov] = 230 * _albedo(x0 - CENTER) * (0.35 + 0.65 * np.clip(n @ light, 0, 1))
    return np.repeat(np.clip(img, 0, 255).astype(np.uint8)[:, :, None], 3, axis=2)


@pytest.fixture(scope="module")
def spinning():
    cams = _cameras()
    verts, faces = sphere(center=tuple(CENTER), radius=RADIUS, subdivisions=4)
    frames = [[_render(c, verts, faces, STEP_DEG * t) for c in cams] for t in range(FRAMES + 1)]
    masks = [silhouette(c, verts, faces) for c in cams]  # the same every frame
    return cams, verts, faces, frames, masks


def _errors(cams, fl, goal):
    """Per row, |target - goal's projection| in pixels."""
    return np.concatenate([np.linalg.norm(fl.pixel[fl.camera == c] + fl.flow[fl.camera == c]
                                          - cam.project(goal[fl.vertex[fl.camera == c]]), axis=1)
                           for c, cam in enumerate(cams)])


def test_normalise_is_contrast_invariant():
    rng = np.random.default_rng(0)
    g = rng.uniform(40, 200, size=(60, 60)).astype(np.float32)
    m = np.ones(g.shape, bool)
    m[:, :10] = False
    a = normalise(g, m, 3.0).astype(float)
    b = normalise(0.5 * g + 20, m, 3.0).astype(float)  # darker shading, other offset
    assert np.all(a[~m] == 128)
    assert np.abs(a - b)[m].mean() < 3.0  # grey levels of 255: the same image up to rounding


@pytest.mark.parametrize("same_camera", [False, True])
def test_synthesized_targets_recover_a_slide_along_the_surface(spinning, same_camera):
    """The mesh stays at rest (what silhouettes allow), the texture turned 6 degrees (the
    equator's points slide 4.2 cm: 6.7 px seen face-on); the targets must be within 0.35 px
    (median) and 1 px (p90) of the material points' true projections.

    The tolerance: DIS on lossless renders of a band-limited texture is good to about 0.1-0.2
    px (0.13 px median measured on the dancer's lossless frames, docs/tracking.md); the renders
    here are not anti-aliased (a pixel takes the texture at its centre) and the synthesized
    image resamples the frame-0 image bilinearly, which smooths it a little against the real
    one; the p90 includes the rows near the sphere's outline, where DIS's window reaches the
    background.
    """
    cams, verts, faces, frames, masks = spinning
    tex = FrameTexture(cams, frames[0], verts, faces, masks=masks)
    assert (tex.source >= 0).mean() > 0.4  # the cameras span 80 degrees: about half the sphere
    fl = synthflow_rows(tex, cams, frames[FRAMES], verts, masks=masks, edge_px=0.0, same_camera=same_camera)
    goal = (verts - CENTER) @ _rot(STEP_DEG * FRAMES).T + CENTER
    err = _errors(cams, fl, goal)
    slide = _errors(cams, dataclasses.replace(fl, flow=0 * fl.flow), goal)
    assert len(fl) > 500
    assert np.median(slide) > 4.0  # the control: zero flow (the mesh where it is) is 4+ px off
    assert np.median(err) < 0.35, np.median(err)
    assert np.percentile(err, 90) < 1.0, np.percentile(err, 90)
    assert np.all((fl.confidence > 0) & (fl.confidence <= 1))


def test_rows_where_the_images_disagree_are_dropped(spinning):
    """A foreign patch in the real frame (an unmodelled occluder: noise over 50 x 50 px of
    the sphere in every camera) is not in the synthesized image; the flow there is
    arbitrary. The agreement test (``min_ncc``) must drop those rows: measured, it keeps 85% of
    the rows and the targets' p95 from the material points is 0.85 px, against 1.70 px without
    it (``min_ncc = -1``, the control); p90 0.63 against 1.16 px."""
    cams, verts, faces, frames, masks = spinning
    tex = FrameTexture(cams, frames[0], verts, faces, masks=masks)
    rng = np.random.default_rng(5)
    real = []
    for img in frames[FRAMES]:
        img = img.copy()
        c0, r0 = W // 2 - 25, H // 2 - 25
        img[r0:r0 + 50, c0:c0 + 50] = rng.integers(0, 255, size=(50, 50, 1)).repeat(3, axis=2)
        real.append(img)
    goal = (verts - CENTER) @ _rot(STEP_DEG * FRAMES).T + CENTER
    gated = synthflow_rows(tex, cams, real, verts, masks=masks, edge_px=0.0)
    every = synthflow_rows(tex, cams, real, verts, masks=masks, edge_px=0.0, min_ncc=-1.0)
    err, err_all = _errors(cams, gated, goal), _errors(cams, every, goal)
    assert len(gated) > 0.6 * len(every)  # the patch covers about a fifth of the sphere's image
    assert np.percentile(err_all, 95) > 1.4, np.percentile(err_all, 95)  # the control sees the patch
    assert np.percentile(err, 95) < 0.6 * np.percentile(err_all, 95), np.percentile(err, 95)
    assert np.percentile(err, 90) < 0.8 and np.median(err) < 0.35


def test_cached_texture_is_the_direct_lookup(spinning):
    """``cached_colour`` (a per-face grid of samples) against ``colour`` (projecting into the
    texture's camera): within 1 grey level at the median and 4 at p90 of 255 (the grid is
    about 1 px apart on this sphere: faces about 6 px across, 7 samples along each edge)."""
    cams, verts, faces, frames, masks = spinning
    tex = FrameTexture(cams, frames[0], verts, faces, masks=masks)
    rng = np.random.default_rng(1)
    f = rng.integers(0, len(faces), 5000)
    b = rng.dirichlet([1.0, 1.0, 1.0], 5000)
    direct, cached = tex.colour(f, b), tex.cached_colour(f, b)
    ok = np.isfinite(direct) & np.isfinite(cached)
    assert ok.sum() > 0.9 * np.isfinite(direct).sum()
    d = np.abs(direct - cached)[ok]
    assert np.median(d) < 1.0 and np.percentile(d, 90) < 4.0, (np.median(d), np.percentile(d, 90))


def test_frame_to_frame_flow_at_the_drifted_mesh_does_not(spinning):
    """The control: flow from frame t-1 to t measured at the unmoved mesh gives one frame's step,
    not the slide since frame 0 (the drift a chained tracker born at the mesh never sees)."""
    from bench.point_tracks import vertex_flow

    cams, verts, faces, frames, masks = spinning
    fl = vertex_flow(cams, frames[FRAMES - 1], frames[FRAMES], verts, faces, masks0=masks, masks1=masks,
                     method="lk")
    goal = (verts - CENTER) @ _rot(STEP_DEG * FRAMES).T + CENTER
    err = _errors(cams, fl, goal)
    assert np.median(err) > 0.6 * (FRAMES - 1) / FRAMES * 6.7 * 0.75  # most of the slide is missed


def test_targets_of_a_correct_mesh_stay_put(spinning):
    """When the predicted mesh is already at the material points (the rotation tracked), the
    targets agree with its projection: the synthesized image equals the real one."""
    cams, verts, faces, frames, masks = spinning
    tex = FrameTexture(cams, frames[0], verts, faces, masks=masks)
    goal = (verts - CENTER) @ _rot(STEP_DEG * FRAMES).T + CENTER
    fl = synthflow_rows(tex, cams, frames[FRAMES], goal, masks=masks, edge_px=0.0)
    err = _errors(cams, fl, goal)
    assert np.median(err) < 0.25 and np.median(np.linalg.norm(fl.flow, axis=1)) < 0.25


def test_anchor_source_rows(spinning):
    """The source's rows are ``track.Anchors`` fields whose targets point at the material points."""
    cams, verts, faces, frames, masks = spinning
    src = SynthFlowAnchorSource(cams, faces, len(verts), images=lambda t: frames[t], masks=lambda t: masks,
                                key_frame=0, key_vertices=verts, edge_px=0.0)
    rows = src.rows(FRAMES, verts, verts)
    n = len(rows["vertex"])
    assert n > 500 and rows["jacobian"].shape == (n, 2, 3) and rows["target"].shape == (n, 2)
    goal = (verts - CENTER) @ _rot(STEP_DEG * FRAMES).T + CENTER
    # target = where the material point is minus the origin's projection (linearised there)
    jac, _ = anchor_arrays(src.flow(frames[FRAMES], verts, masks), cams, verts[rows["vertex"]])
    lin = np.einsum("nij,nj->ni", jac, goal[rows["vertex"]] - verts[rows["vertex"]])
    assert np.median(np.linalg.norm(rows["target"] - lin, axis=1)) < 0.5


def test_anchor_source_of_a_scene_blanks_with_the_runs_silhouettes(spinning, tmp_path):
    """``anchor_source`` reads the scene's frames; given a run directory it blanks with the
    run's silhouettes, as ``mvtrack track`` does: the rows equal those of a source handed the
    same images and masks directly."""
    from mvtrack.recon.fileio import write_png
    from mvtrack.recon.layout import RunLayout

    cams, verts, faces, frames, masks = spinning

    class _Scene:  # the part of recon.Scene the source reads
        cameras = cams

        def frame(self, name, t):
            return frames[t][[c.name for c in cams].index(name)]

    run = RunLayout(tmp_path)
    for t in (0, FRAMES):
        for c, m in zip(cams, masks, strict=True):
            write_png(run.silhouette(c.name, t), m)
    src = anchor_source(_Scene(), verts, faces, key_frame=0, masks=tmp_path)
    direct = SynthFlowAnchorSource(cams, faces, len(verts), images=lambda t: frames[t], masks=lambda t: masks,
                                   key_frame=0, key_vertices=verts)
    a, b = src.rows(FRAMES, verts, verts), direct.rows(FRAMES, verts, verts)
    assert len(a["vertex"]) > 500 and all(np.array_equal(a[k], b[k]) for k in a)


def test_rows_of_two_halves_of_the_cameras_are_the_rows_of_all(spinning):
    """``rows(cameras=)``: a camera's rows do not depend on the others', so the track stage's
    two threads may measure two halves side by side; concatenated they equal one call's rows
    to the bit (and every half has rows: the split is not vacuous)."""
    cams, verts, faces, frames, masks = spinning
    src = SynthFlowAnchorSource(cams, faces, len(verts), images=lambda t: frames[t], masks=lambda t: masks,
                                key_frame=0, key_vertices=verts)
    whole = src.rows(FRAMES, verts, verts)
    h = src.n_cameras // 2
    halves = [src.rows(FRAMES, verts, verts, cameras=range(i, j)) for i, j in ((0, h), (h, src.n_cameras))]
    assert all(len(p["vertex"]) > 100 for p in halves)
    for k in whole:
        assert np.array_equal(whole[k], np.concatenate([p[k] for p in halves])), k
