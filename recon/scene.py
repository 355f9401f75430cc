"""Read a scene directory (DESIGN.md §3): cameras, colour frames, plates, given masks, truth.

``Scene.open`` checks everything that can be checked without decoding every frame: every
camera has a source (``images/<cam>/NNNNNN.png``, preferred as lossless, or
``videos/<cam>.mp4``; when both exist their frame counts must agree), no source lacks a
camera, all sources have the same frame count and the calibrated image size, masks and plates
(when present) exist for every camera. A video's frame count is its header's once the last
announced frame is seen to decode (and nothing after it); a header that lies (the studio AVIs
announce 428 frames and decode 426) is replaced by the count of decodable frames, with a
message in ``Scene.warnings``. Errors are ``InputError`` naming the file, the
camera and the frame.
"""

from __future__ import annotations

import re
from pathlib import Path

import cv2
import numpy as np
from mvtrack.checks import InputError
from mvtrack.recon.calibration import read_calibration
from mvtrack.recon.camera import Camera
from mvtrack.recon.fileio import read_json, read_mask, read_png
from mvtrack.recon.layout import SceneLayout
from mvtrack.recon.meshio import read_mesh

__all__ = ["Scene"]

_FRAME_RE = re.compile(r"^(\d{6})\.png$")
_MAX_SKIP = 32  # frames decoded and dropped rather than seeking (a seek can cost ~100 decodes)


def _frame_files(directory: Path) -> list[Path]:
    if not directory.is_dir():
        raise InputError(f"{directory}: directory not found")
    files = sorted(p for p in directory.iterdir() if _FRAME_RE.match(p.name))
    for i, p in enumerate(files):
        if p.name != f"{i:06d}.png":
            raise InputError(
                f"{directory}: frames must be numbered 000000.png, 000001.png, ... "
                f"without gaps; frame {i} is missing (found {p.name})"
            )
    return files


class _Video:
    """A video file read frame by frame; sequential reads avoid seeking.

    The frame count is the header's when its last announced frame decodes and no frame follows
    it; otherwise (headers of some AVI writers count frames that were never written) the frames
    that decode are counted, and ``warning`` says so.
    """

    def __init__(self, path: Path):
        self.path = path
        self.cap = cv2.VideoCapture(str(path))
        if not self.cap.isOpened():
            raise InputError(f"{path}: cannot open video (unsupported codec or corrupt file)")
        self.header_frames = int(self.cap.get(cv2.CAP_PROP_FRAME_COUNT))
        self.width = int(self.cap.get(cv2.CAP_PROP_FRAME_WIDTH))
        self.height = int(self.cap.get(cv2.CAP_PROP_FRAME_HEIGHT))
        self.n_frames = self._decodable_frames()
        self.warning = None
        if self.n_frames != self.header_frames:
            self.warning = (f"{path}: the header announces {self.header_frames} frames but "
                            f"{self.n_frames} decode; using {self.n_frames}")

    def _header_is_right(self) -> bool:
        n = self.header_frames
        if n <= 0:
            return False
        self.cap.set(cv2.CAP_PROP_POS_FRAMES, n - 1)
        if not self.cap.grab():
            return False
        return not self.cap.grab()  # nothing after the last announced frame

    def _decodable_frames(self) -> int:
        if self._header_is_right():
            n = self.header_frames
        else:
            self.cap.release()  # count from the start on a fresh handle (no seek involved)
            self.cap = cv2.VideoCapture(str(self.path))
            n = 0
            while self.cap.grab():
                n += 1
        self.pos = -1  # position unknown: the next read seeks
        return n

    def read(self, t: int) -> np.ndarray:
        if 0 <= self.pos < t <= self.pos + _MAX_SKIP:
            # a short skip forward (a worker given every other frame): decoding the frames in
            # between is cheaper than a seek, which decodes from the previous keyframe
            while self.pos < t and self.cap.grab():
                self.pos += 1
        elif t != self.pos:
            self.cap.set(cv2.CAP_PROP_POS_FRAMES, t)
        ok, img = self.cap.read()
        if not ok or img is None:
            self.pos = -1
            raise InputError(f"{self.path}: cannot decode frame {t} (of {self.n_frames})")
        self.pos = t + 1
        return cv2.cvtColor(img, cv2.COLOR_BGR2RGB)

    def release(self) -> int:
        """Close the file; returns the frame count."""
        self.cap.release()
        return self.n_frames

    def read_spaced(self, max_frames: int) -> np.ndarray:
        """(N, H, W, 3) uint8: every k-th frame, N <= max_frames, read sequentially."""
        step = max(1, -(-self.n_frames // max_frames))
        frames = []
        for t in range(0, self.n_frames, step):
            frames.append(self.read(t))
        self.release()
        if not frames:
            raise InputError(f"{self.path}: video has no frames")
        return np.stack(frames)


class Scene:
    """An opened scene directory. Build with ``Scene.open(path)``.

    Attributes
    ----------
    root : Path
    cameras : list of C Camera
    n_frames : int
        T, the frame count shared by every camera.
    fps : float or None
    volume : tuple of two (3,) float64 or None
        Volume of interest ``(min, max)`` from scene.json (metres, world).
    meta : dict
        The parsed scene.json (empty without one).
    has_masks, has_background, has_gt_meshes, has_gt_masks : bool
    has_frames : bool
        Colour frames exist (a scene may bring masks only).
    warnings : list of str
        What was read differently from what the files claim (a video whose header announces
        frames that do not decode: its decodable frames are used).
    """

    def __init__(
        self,
        root: Path,
        cameras: list[Camera],
        meta: dict,
        sources: dict,
        n_frames: int,
        has_masks: bool,
        backgrounds: dict,
        has_gt_meshes: bool,
        has_gt_masks: bool,
    ):
        self.root = root
        self.layout = SceneLayout(root)
        self.cameras = cameras
        self.meta = meta
        self._sources = sources  # camera -> ("video", Path) | ("images", [Path])
        self._videos: dict[str, _Video] = {}
        self.n_frames = n_frames
        self.has_masks = has_masks
        self._backgrounds = backgrounds  # camera -> Path
        self.has_gt_meshes = has_gt_meshes
        self.has_gt_masks = has_gt_masks
        self.warnings: list[str] = []
        self.fps = meta.get("fps")
        vol = meta.get("volume")
        self.volume = (
            None if vol is None else (np.asarray(vol["min"], float), np.asarray(vol["max"], float))
        )

    @property
    def has_frames(self) -> bool:
        return bool(self._sources)

    def is_video(self, camera: str) -> bool:
        """True when ``camera``'s colour frames are read from a video file (``videos/``: a lossy
        codec, chroma at half resolution), False for ``images/``."""
        self.camera(camera)
        return camera in self._sources and self._sources[camera][0] == "video"

    @property
    def has_background(self) -> bool:
        return bool(self._backgrounds)

    # ------------------------------------------------------------------ opening
    @classmethod
    def open(cls, path: str | Path) -> Scene:
        """Open and check a scene directory.

        Raises
        ------
        InputError
            Missing calibration; a camera without frames or frames without a camera; frame
            counts that differ between cameras or from scene.json; an image size that differs
            from the calibration; incomplete masks or plates; a malformed scene.json.
        """
        root = Path(path)
        if not root.is_dir():
            raise InputError(f"{root}: scene directory not found")
        lay = SceneLayout(root)
        cameras = read_calibration(lay.calibration)
        meta = cls._read_meta(lay.scene_json)
        names = [c.name for c in cameras]
        if (
            not (root / "videos").is_dir()
            and not (root / "images").is_dir()
            and (root / "masks").is_dir()
        ):
            # masks only (e.g. footage segmented elsewhere): frame count from the masks
            sources, n_frames = {}, len(_frame_files(lay.mask_dir(names[0])))
            opened, warnings = {}, []
        else:
            sources, n_frames, opened, warnings = cls._find_sources(root, lay, cameras)
        expected = meta.get("n_frames")
        if expected is not None and expected != n_frames:
            raise InputError(
                f"{lay.scene_json}: n_frames is {expected} but the cameras have {n_frames} frames"
            )
        has_masks = cls._check_frame_dirs(root / "masks", names, n_frames, "masks")
        has_gt_masks = cls._check_frame_dirs(root / "gt" / "masks", names, n_frames, "gt/masks")
        gt_dir = root / "gt" / "meshes"
        has_gt_meshes = gt_dir.is_dir() and any(gt_dir.glob("*.ply"))
        backgrounds = cls._find_backgrounds(root, lay, names)
        scene = cls(
            root,
            cameras,
            meta,
            sources,
            n_frames,
            has_masks,
            backgrounds,
            has_gt_meshes,
            has_gt_masks,
        )
        scene._videos.update(opened)
        scene.warnings = warnings
        scene._check_sizes()
        return scene

    @staticmethod
    def _read_meta(path: Path) -> dict:
        if not path.is_file():
            return {}
        meta = read_json(path)
        if not isinstance(meta, dict):
            raise InputError(f"{path}: expected a JSON object")
        vol = meta.get("volume")
        if vol is not None:
            try:
                lo = np.asarray(vol["min"], dtype=float)
                hi = np.asarray(vol["max"], dtype=float)
            except (KeyError, TypeError, ValueError):
                raise InputError(
                    f"{path}: 'volume' must be {{'min': [x, y, z], 'max': [x, y, z]}}"
                ) from None
            if (
                lo.shape != (3,)
                or hi.shape != (3,)
                or not np.all(np.isfinite(lo))
                or np.any(hi <= lo)
            ):
                raise InputError(
                    f"{path}: 'volume' needs finite 3-vectors with max > min, got {vol!r}"
                )
        for key in ("fps",):
            if key in meta and (not isinstance(meta[key], (int, float)) or meta[key] <= 0):
                raise InputError(f"{path}: '{key}' must be a positive number, got {meta[key]!r}")
        if "n_frames" in meta and (not isinstance(meta["n_frames"], int) or meta["n_frames"] <= 0):
            raise InputError(
                f"{path}: 'n_frames' must be a positive integer, got {meta['n_frames']!r}"
            )
        return meta

    @staticmethod
    def _find_sources(root: Path, lay: SceneLayout, cameras: list[Camera]):
        """Each camera's frames: ``(sources, n_frames, opened videos, warnings)``."""
        names = {c.name for c in cameras}
        vid_dir, img_dir = root / "videos", root / "images"
        videos = {p.stem: p for p in vid_dir.glob("*.mp4")} if vid_dir.is_dir() else {}
        images = {p.name: p for p in img_dir.iterdir() if p.is_dir()} if img_dir.is_dir() else {}
        for name, p in sorted({**videos, **images}.items()):
            if name not in names:
                raise InputError(
                    f"{p}: no camera named {name!r} in {lay.calibration} (cameras: {sorted(names)})"
                )
        sources, counts, opened, warnings, how = {}, {}, {}, [], {}
        for cam in cameras:
            if cam.name in images:  # lossless, preferred when both exist
                files = _frame_files(images[cam.name])
                sources[cam.name] = ("images", files)
                counts[cam.name] = len(files)
                how[cam.name] = f"{len(files)} images in {images[cam.name]}"
                if cam.name in videos:
                    n_video = _Video(videos[cam.name]).release()
                    if n_video != len(files):
                        raise InputError(
                            f"camera {cam.name!r}: {videos[cam.name]} has {n_video} frames but "
                            f"{images[cam.name]} has {len(files)}"
                        )
            elif cam.name in videos:
                vid = _Video(videos[cam.name])
                sources[cam.name] = ("video", videos[cam.name])
                opened[cam.name] = vid
                counts[cam.name] = vid.n_frames
                how[cam.name] = f"{vid.n_frames} decodable frames in {videos[cam.name]}"
                if vid.warning:
                    warnings.append(vid.warning)
                    how[cam.name] += f" (the header announces {vid.header_frames})"
            else:
                raise InputError(
                    f"camera {cam.name!r}: no frames (expected {lay.video(cam.name)} "
                    f"or {lay.image_dir(cam.name)}/000000.png ...)"
                )
            if counts[cam.name] == 0:
                raise InputError(f"camera {cam.name!r}: {sources[cam.name][1]} has no frames")
        first = cameras[0].name
        for name, n in counts.items():
            if n != counts[first]:
                for vid in opened.values():
                    vid.release()
                raise InputError(
                    f"camera {name!r} has {n} frames but camera {first!r} has {counts[first]}; "
                    f"all cameras need the same frame count ({name}: {how[name]}; "
                    f"{first}: {how[first]})"
                )
        return sources, counts[first], opened, warnings

    @staticmethod
    def _check_frame_dirs(base: Path, names: list[str], n_frames: int, what: str) -> bool:
        if not base.is_dir():
            return False
        for name in names:
            d = base / name
            if not d.is_dir():
                raise InputError(f"{d}: {what} missing for camera {name!r}")
            n = len(_frame_files(d))
            if n != n_frames:
                raise InputError(f"{d}: camera {name!r} has {n} {what} for {n_frames} frames")
        return True

    @staticmethod
    def _find_backgrounds(root: Path, lay: SceneLayout, names: list[str]) -> dict:
        if not (root / "background").is_dir():
            return {}
        found = {}
        for name in names:
            png, mp4 = lay.background_image(name), lay.background_video(name)
            if png.is_file():
                found[name] = png
            elif mp4.is_file():
                found[name] = mp4
        if found and len(found) != len(names):
            missing = sorted(set(names) - set(found))
            raise InputError(
                f"{root / 'background'}: no plate for camera(s) {missing} "
                f"(expected background/<camera>.png or .mp4)"
            )
        return found

    def _check_sizes(self) -> None:
        for cam in self.cameras:
            if cam.name not in self._sources:
                continue
            kind, src = self._sources[cam.name]
            if kind == "video":
                vid = self._video(cam.name)
                size, where = (vid.width, vid.height), src
            else:
                img = read_png(src[0])
                size, where = (img.shape[1], img.shape[0]), src[0]
            if size != (cam.width, cam.height):
                raise InputError(
                    f"{where}: camera {cam.name!r} frames are {size[0]}x{size[1]} but "
                    f"the calibration says {cam.width}x{cam.height}"
                )

    # ------------------------------------------------------------------ access
    def camera(self, name: str) -> Camera:
        for cam in self.cameras:
            if cam.name == name:
                return cam
        raise InputError(f"{self.root}: no camera named {name!r}")

    def _video(self, name: str) -> _Video:
        if name not in self._videos:
            self._videos[name] = _Video(self._sources[name][1])
        return self._videos[name]

    def _check_frame(self, t: int) -> None:
        if not 0 <= t < self.n_frames:
            raise InputError(f"{self.root}: frame {t} out of range [0, {self.n_frames})")

    def frame(self, camera: str, t: int) -> np.ndarray:
        """(H, W, 3) uint8 RGB colour frame ``t`` of ``camera``."""
        self._check_frame(t)
        cam = self.camera(camera)
        if camera not in self._sources:
            raise InputError(
                f"{self.root}: no colour frames (videos/ or images/) for camera {camera!r}"
            )
        kind, src = self._sources[camera]
        img = self._video(camera).read(t) if kind == "video" else read_png(src[t])
        if img.shape[:2] != (cam.height, cam.width):
            raise InputError(
                f"{src if kind == 'video' else src[t]}: frame {t} of camera {camera!r} "
                f"is {img.shape[1]}x{img.shape[0]}, expected {cam.width}x{cam.height}"
            )
        return img

    def given_mask(self, camera: str, t: int) -> np.ndarray:
        """(H, W) bool given silhouette (``masks/<camera>/NNNNNN.png``)."""
        self._check_frame(t)
        if not self.has_masks:
            raise InputError(f"{self.root}: scene has no masks/ directory")
        cam = self.camera(camera)
        return read_mask(self.layout.mask(camera, t), shape=(cam.height, cam.width))

    def gt_mask(self, camera: str, t: int) -> np.ndarray:
        """(H, W) bool exact silhouette (``gt/masks/<camera>/NNNNNN.png``)."""
        self._check_frame(t)
        if not self.has_gt_masks:
            raise InputError(f"{self.root}: scene has no gt/masks/ directory")
        cam = self.camera(camera)
        return read_mask(self.layout.gt_mask(camera, t), shape=(cam.height, cam.width))

    def gt_mesh(self, t: int):
        """Ground-truth mesh of frame ``t``: ``vertices (V, 3) float64``, ``faces (F, 3) int64``."""
        self._check_frame(t)
        return read_mesh(self.layout.gt_mesh(t))

    def background(self, camera: str, *, max_frames: int = 100) -> np.ndarray:
        """(N, H, W, 3) uint8 RGB frames of the clean plate.

        N = 1 for a png plate; for a video of the empty studio, at most ``max_frames`` evenly
        spaced frames (enough for per-pixel statistics, bounded memory).
        """
        if camera not in self._backgrounds:
            raise InputError(f"{self.root}: no background plate for camera {camera!r}")
        cam = self.camera(camera)
        path = self._backgrounds[camera]
        frames = read_png(path)[None] if path.suffix == ".png" else _Video(path).read_spaced(max_frames)
        if frames.shape[1:3] != (cam.height, cam.width):
            raise InputError(
                f"{path}: plate of camera {camera!r} is {frames.shape[2]}x{frames.shape[1]}, "
                f"expected {cam.width}x{cam.height}"
            )
        return frames

    def close(self) -> None:
        for vid in self._videos.values():
            vid.cap.release()
        self._videos.clear()

    def __repr__(self) -> str:
        return f"Scene({str(self.root)!r}, {len(self.cameras)} cameras, {self.n_frames} frames)"
