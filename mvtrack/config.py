"""The pipeline's configuration: one section per stage, loaded from TOML or JSON presets.

A config file has one table per stage (``[segmentation]``, ``[carving]``, ``[meshing]``,
``[track]``, ``[sequence]``, ``[refine]``, ``[detail]``, ``[eval]``); every key is an option of that stage's
frozen config dataclass, and
missing keys take the dataclass defaults. Presets (``fast``, ``default``, ``quality``) are such
files shipped in ``mvtrack/presets/``. The resolved config is saved in ``run.json`` with every run.
"""

from __future__ import annotations

import dataclasses
import json
from importlib import resources
from pathlib import Path
from typing import Any

import tomllib

from mvtrack.checks import InputError, config_from_dict, config_to_dict
from mvtrack.eval.config import EvalConfig
from mvtrack.recon.auto import AUTO_OPTIONS, choose_recon_settings
from mvtrack.recon.config import CarvingConfig, MeshingConfig, SegmentationConfig
from mvtrack.track.config import TrackConfig
from mvtrack.track.detail import DetailConfig
from mvtrack.track.refine import RefineConfig
from mvtrack.track_stage import SequenceConfig

__all__ = ["PipelineConfig", "PRESETS", "AUTO_OPTIONS", "load_config", "load_config_with", "preset_text",
           "user_options", "choose_from_data"]

PRESETS = ("fast", "default", "quality")


@dataclasses.dataclass(frozen=True)
class PipelineConfig:
    """Every stage's config. Build with ``load_config``; saved as ``config_to_dict(cfg)``."""

    segmentation: SegmentationConfig = dataclasses.field(default_factory=SegmentationConfig)
    carving: CarvingConfig = dataclasses.field(default_factory=CarvingConfig)
    meshing: MeshingConfig = dataclasses.field(default_factory=MeshingConfig)
    track: TrackConfig = dataclasses.field(default_factory=TrackConfig)
    sequence: SequenceConfig = dataclasses.field(default_factory=SequenceConfig)
    refine: RefineConfig = dataclasses.field(default_factory=RefineConfig)
    detail: DetailConfig = dataclasses.field(default_factory=DetailConfig)
    eval: EvalConfig = dataclasses.field(default_factory=EvalConfig)

    def to_dict(self) -> dict[str, Any]:
        return config_to_dict(self)

    @classmethod
    def from_dict(cls, data: dict[str, Any], *, where: str = "config") -> PipelineConfig:
        return config_from_dict(cls, data, where=where)

    def replace(self, section: str, **changes: Any) -> PipelineConfig:
        """A copy with options of one section changed (validated again)."""
        return dataclasses.replace(self, **{section: dataclasses.replace(getattr(self, section), **changes)})


def preset_text(name: str) -> str:
    """The TOML text of a shipped preset."""
    if name not in PRESETS:
        raise InputError(f"unknown preset {name!r}; choose one of {', '.join(PRESETS)}")
    return resources.files("mvtrack.presets").joinpath(f"{name}.toml").read_text(encoding="utf-8")


def _parse(text: str, where: str, suffix: str) -> dict[str, Any]:
    try:
        return json.loads(text) if suffix == ".json" else tomllib.loads(text)
    except (json.JSONDecodeError, tomllib.TOMLDecodeError) as exc:
        raise InputError(f"{where}: cannot parse ({exc})") from None


def load_config(path: str | Path | None = None, *, preset: str | None = None) -> PipelineConfig:
    """Resolve the pipeline config: a preset (default ``"default"``) overlaid by a file.

    Parameters
    ----------
    path : path, optional
        A ``.toml`` or ``.json`` file with per-stage tables; keys override the preset's.
    preset : {"fast", "default", "quality"}, optional

    Raises
    ------
    InputError
        Unparsable file, unknown section or option, invalid value (the message names the file,
        section and option).
    """
    name = preset or "default"
    data = _parse(preset_text(name), f"preset {name}", ".toml")
    where = f"preset {name}"
    if path is not None:
        path = Path(path)
        if not path.is_file():
            raise InputError(f"{path}: config file not found")
        user = _parse(path.read_text(encoding="utf-8"), str(path), path.suffix.lower())
        for section, values in user.items():
            if isinstance(values, dict) and isinstance(data.get(section), dict):
                data[section] = {**data[section], **values}
            else:
                data[section] = values
        where = str(path)
    try:
        return PipelineConfig.from_dict(data, where=where)
    except ValueError as exc:
        raise InputError(str(exc)) from None


def load_config_with(path: str | Path | None, preset: str | None, overrides: dict[str, dict[str, Any]], *,
                     what: str) -> PipelineConfig:
    """``load_config`` then command-line overrides: preset < file < flags.

    Parameters
    ----------
    overrides : dict
        Section -> {option: value}; ``None`` values (flags not given) are left out.
    what : str
        Names the options in errors (e.g. ``"recon options"``).

    Raises
    ------
    InputError
        A flag's value is invalid for its option.
    """
    cfg = load_config(path, preset=preset)
    try:
        for section, opts in overrides.items():
            given = {k: v for k, v in opts.items() if v is not None}
            if given:
                cfg = cfg.replace(section, **given)
    except ValueError as exc:
        raise InputError(f"{what}: {exc}") from None
    return cfg


def user_options(path: str | Path | None, overrides: dict[str, dict[str, Any]] | None = None) -> frozenset[str]:
    """``"section.option"`` names a config file and command-line flags set (presets excluded).

    The data-chosen options (``AUTO_OPTIONS``) among them stay as the user set them.
    """
    names: set[str] = set()
    if path is not None and Path(path).is_file():
        user = _parse(Path(path).read_text(encoding="utf-8"), str(path), Path(path).suffix.lower())
        names |= {f"{s}.{k}" for s, values in user.items() if isinstance(values, dict) for k in values}
    for section, opts in (overrides or {}).items():
        names |= {f"{section}.{k}" for k, v in opts.items() if v is not None}
    return frozenset(names)


def choose_from_data(cfg: PipelineConfig, scene, *, options=AUTO_OPTIONS, fixed=frozenset()
                     ) -> tuple[PipelineConfig, dict[str, dict[str, Any]]]:
    """``cfg`` with the options the user left unset chosen from the scene (``recon.auto``).

    An option is chosen when it is in ``options``, not in ``fixed`` (set in a file or by a flag,
    see ``user_options``) and still at its stage default (``segmentation.method``: ``"auto"``),
    so a value set in Python code is kept too.

    Returns
    -------
    cfg : PipelineConfig
    record : dict
        ``"section.option"`` -> ``{"value", "reason"}`` for every option of ``AUTO_OPTIONS``
        (``"set by the user"`` for the kept ones); saved in ``run.json`` as ``"auto"``.
    """
    defaults = PipelineConfig()
    free = []
    for name in options:
        section, opt = name.split(".")
        if name not in fixed and getattr(getattr(cfg, section), opt) == getattr(getattr(defaults, section), opt):
            free.append(name)
    seg, carv, choices = choose_recon_settings(scene, cfg.segmentation, cfg.carving, cfg.meshing, options=free)
    out = dataclasses.replace(cfg, segmentation=seg, carving=carv)
    record = {}
    for name in AUTO_OPTIONS:
        section, opt = name.split(".")
        value = getattr(getattr(out, section), opt)
        reason = choices[name].reason if name in choices else "set by the user"
        record[name] = {"value": value, "reason": reason}
    return out, record
