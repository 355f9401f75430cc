"""Hard frames on real-like motion never freeze the sequence (issue 15): a sudden non-rigid
swing and a 3-frame data dropout are both recovered.

The subject is a closed, bulging elliptic tube 1 m tall, 6-15 cm across (~2.5 cm edges, 802 vertices), observed
as 4000 noisy samples of its true surface per frame (1 mm noise); the reference is the truth's
frame 0, so the vertex error is the distance to the same truth vertex. "Recovered" is the
issue's bound: the mean vertex error is back within 1.2x its value before the event within 5
frames and stays there. A tracker that returned the reference unmoved, or held the pose from
before the event, would be off by the event's motion (10+ cm), far outside it.
"""

from __future__ import annotations

import numpy as np
import pytest
from mvtrack.track import FrameStatus, Reference, SequenceTracker
from mvtrack.track.detail import DetailConfig

from tests.track.synth import sample_points

RINGS, AROUND, RADIUS, HEIGHT = 40, 20, 0.08, 1.0


def _tube() -> tuple[np.ndarray, np.ndarray]:
    # elliptic, with a radius that bulges along the height: nothing slides along the surface
    # unseen (a circular cylinder could turn about or slide along its axis at no data cost)
    a = 2 * np.pi * np.arange(AROUND) / AROUND
    z = np.linspace(0.0, HEIGHT, RINGS)
    r = RADIUS * (1.0 + 0.35 * np.sin(3 * np.pi * z / HEIGHT))
    ring = np.concatenate([np.stack([1.4 * rz * np.cos(a), 0.75 * rz * np.sin(a)], axis=1) for rz in r])
    v = np.concatenate([np.column_stack([ring, np.repeat(z, AROUND)]),
                        [[0.0, 0.0, 0.0], [0.0, 0.0, HEIGHT]]])
    f = []
    for r in range(RINGS - 1):
        for i in range(AROUND):
            a0, a1 = r * AROUND + i, r * AROUND + (i + 1) % AROUND
            b0, b1 = a0 + AROUND, a1 + AROUND
            f += [[a0, a1, b1], [a0, b1, b0]]
    bottom, top = RINGS * AROUND, RINGS * AROUND + 1
    for i in range(AROUND):
        f.append([bottom, (i + 1) % AROUND, i])
        f.append([top, (RINGS - 1) * AROUND + i, (RINGS - 1) * AROUND + (i + 1) % AROUND])
    return v + [0.0, 0.0, 0.5], np.asarray(f, dtype=np.int64)


def _bend(v: np.ndarray, angle: float, shift=(0.0, 0.0, 0.0), spin: float = 0.0) -> np.ndarray:
    """The upper half of the tube swung about y by ``angle`` (radians) at a joint 10 cm wide (a
    limb at an elbow: rigid parts, a non-rigid bend between them), then spun about the vertical
    axis and shifted."""
    z0 = 0.5 + 0.5
    u = np.clip((v[:, 2] - (z0 - 0.05)) / 0.1, 0.0, 1.0)
    s = u * u * (3 - 2 * u)
    phi = angle * s
    x, z = v[:, 0], v[:, 2] - z0
    out = v.copy()
    out[:, 0] = np.where(s > 0, x * np.cos(phi) + z * np.sin(phi), x)
    out[:, 2] = np.where(s > 0, -x * np.sin(phi) + z * np.cos(phi) + z0, v[:, 2])
    c, si = np.cos(spin), np.sin(spin)
    out[:, :2] = out[:, :2] @ np.array([[c, -si], [si, c]]).T
    return out + shift


def _run(truth, faces, drop=()):
    st = SequenceTracker(Reference(truth[0], faces), range(len(truth)), detail=DetailConfig(enabled=False))
    outs = []
    for t in st.order:
        p, n = (None, None) if t in drop else sample_points(truth[t], faces, 4000, noise=0.001, seed=t)
        outs.append(st.step(p, n, frame=t))
    err = np.array([np.linalg.norm(o.vertices - x, axis=1).mean() for o, x in zip(outs, truth)])
    return outs, err


@pytest.fixture(scope="module")
def tube():
    return _tube()


def test_a_sudden_non_rigid_swing_is_caught(tube):
    v, f = tube
    # 6 quiet frames (the old guard's median rigidity would be tiny), then the upper half kicks
    # out by 25 degrees in one frame (the tip moves 16 cm, over 6 mean edges), holds, and swings
    # back over two frames: the fit after it is as good as before only if the swing was followed
    angles = np.radians([0, 0.5, 1, 1.5, 2, 2.5, 27.5, 27.5, 15, 2.5, 2.5, 2.5, 2.5, 2.5])
    truth = [_bend(v, a, shift=(0.004 * t, 0.0, 0.0)) for t, a in enumerate(angles)]
    tip_move = np.linalg.norm(truth[6] - truth[5], axis=1).max()
    assert tip_move > 0.15  # the event is large: a frozen or lagging mesh cannot hide in the bound
    outs, err = _run(truth, f)
    assert all(o.status is FrameStatus.OK for o in outs)  # nothing held
    assert err[6] < tip_move / 10  # followed in the frame of the swing (the mean error is 1-2 cm)
    before = err[5]
    assert np.all(err[11:] <= 1.2 * before), (before, err)
    # and the control: the pose before the swing is far from the truth during it
    assert np.linalg.norm(outs[5].vertices - truth[6], axis=1).mean() > 5 * before


def test_a_three_frame_dropout_is_recovered(tube):
    v, f = tube
    # steady motion of a bent tube: 1.5 cm and 3 degrees of spin per frame; frames 5-7 have no
    # data (a changing bend would raise the error with or without the dropout: the rigidity
    # prior is the reference's shape)
    truth = [_bend(v, np.radians(10), shift=(0.015 * t, 0.0, 0.0), spin=np.radians(3 * t)) for t in range(16)]
    outs, err = _run(truth, f, drop=(5, 6, 7))
    assert [o.status for o in outs[5:8]] == [FrameStatus.NO_DATA] * 3
    assert all(o.status is FrameStatus.OK for i, o in enumerate(outs) if i not in (5, 6, 7))
    before = err[4]
    assert np.all(err[8 + 5:] <= 1.2 * before), (before, err)
    # control: the held pose is 4 frames (6 cm, 12 degrees) behind when the data returns
    assert np.linalg.norm(outs[7].vertices - truth[8], axis=1).mean() > 5 * before


def _moving(v, n=16):
    # a bent tube in steady motion: 1.5 cm and 3 degrees of spin per frame
    return [_bend(v, np.radians(10), shift=(0.015 * t, 0.0, 0.0), spin=np.radians(3 * t)) for t in range(n)]


def test_a_frame_every_start_fails_alike_is_held_and_the_next_is_back(tube):
    # frame 8 sees only the lower 60% of the tube (the top occluded): the unsupported share
    # jumps 0 -> ~0.3, far over the test's rise, for every start alike. Agreeing attempts are
    # no evidence that the fit is right (on bench_long's sparse rig keeping such fits cost 0.8
    # point over frames 36-60), so the frame holds; the hold must cost no later frame: frame 9
    # is tracked back to within 1.2x the error before the event, though the held pose lags it
    # by two frames' motion (3 cm, 6 degrees)
    v, f = tube
    truth = _moving(v)
    st = SequenceTracker(Reference(truth[0], f), range(len(truth)), detail=DetailConfig(enabled=False))
    outs = []
    for t in st.order:
        p, n = sample_points(truth[t], f, 4000, noise=0.001, seed=t)
        if t == 8:
            keep = p[:, 2] < np.quantile(p[:, 2], 0.6)
            p, n = p[keep], n[keep]
        outs.append(st.step(p, n, frame=t))
    err = np.array([np.linalg.norm(o.vertices - x, axis=1).mean() for o, x in zip(outs, truth)])
    rec = outs[8].record["recovery"]
    assert outs[8].status is FrameStatus.DIVERGED and len(rec["tried"]) == 5  # every attempt failed
    assert all(o.status is FrameStatus.OK for i, o in enumerate(outs) if i != 8)
    before = err[7]
    assert np.all(err[9:] <= 1.2 * before), (before, err)
    # control: the held pose is far from frame 9's truth (a tracker stuck on it would fail)
    assert np.linalg.norm(outs[8].vertices - truth[9], axis=1).mean() > 3 * err[9]


def test_a_failed_first_fit_is_not_kept_when_an_attempt_passes(tube, monkeypatch):
    # frame 8's first fit is made to fail the test; the other start then passes. The passing
    # attempt is kept, not the failed first fit, even though the two score alike here (keeping
    # the failed fit as ok lost pdance's leg from frame 99 on: docs/tracking.md). Control: the
    # two fits differ by more than a millimetre, so keeping either cannot pass for the other
    v, f = tube
    truth = _moving(v, 10)

    def run(force):
        st = SequenceTracker(Reference(truth[0], f), range(len(truth)), detail=DetailConfig(enabled=False))
        outs, other = [], None
        for t in st.order:
            p, n = sample_points(truth[t], f, 4000, noise=0.001, seed=t)
            if force and t == 8:
                real, calls = st._hard, []

                def hard(q, real=real, calls=calls):
                    calls.append(q)
                    return "forced" if len(calls) == 1 else real(q)

                monkeypatch.setattr(st, "_hard", hard)
                starts = {"previous": st.state.motions, "prediction": st._prediction()}
            outs.append(st.step(p, n, frame=t))
            if force and t == 8:
                monkeypatch.undo()
                rec = outs[-1].record["recovery"]
                other = st.tracker.vertices_of(st._em(p, n, starts[rec["tried"][1]]).motions)
        return outs, other

    plain, _ = run(False)
    forced, other = run(True)
    rec = forced[8].record
    assert rec["first_attempt"] == "forced" and forced[8].status is FrameStatus.OK
    assert rec["recovery"]["kept"] == rec["recovery"]["tried"][1] != rec["recovery"]["tried"][0]
    assert np.abs(forced[8].vertices - other).max() < 1e-9  # metres: the passing attempt's fit
    # control: that fit is another fit than the first, up to 2.7 mm away
    assert np.linalg.norm(other - plain[8].vertices, axis=1).max() > 0.001  # 1 mm (measured 2.7)
