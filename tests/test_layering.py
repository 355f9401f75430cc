"""The dependency direction of DESIGN.md §1, checked on the source: mvtrack -> {data_synth,
recon, track, eval}; data_synth -> recon; eval -> recon; track -> nothing of ours but checks
and geometry; geometry -> checks only; checks -> nothing of ours; nothing imports mvtrack."""

import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
OURS = {"mvtrack", "recon", "track", "eval", "data_synth", "checks", "geometry"}
ALLOWED = {
    "mvtrack": {"mvtrack", "recon", "track", "eval", "data_synth", "checks", "geometry"},
    "data_synth": {"data_synth", "recon", "checks", "geometry"},
    "eval": {"eval", "recon", "checks", "geometry"},
    "recon": {"recon", "checks", "geometry"},
    "track": {"track", "checks", "geometry"},
    "geometry": {"geometry", "checks"},
    "checks": {"checks"},
}


def _imports(path: Path) -> set[str]:
    tree = ast.parse(path.read_text(encoding="utf-8"))
    names = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            names |= {_package(a.name) for a in node.names}
        elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
            names.add(_package(node.module))
    return names & OURS


def _package(module: str) -> str:
    """``mvtrack.recon.camera`` -> ``recon``; ``mvtrack.cli`` -> ``mvtrack``; bare top-level names
    (``recon.camera``) keep their first part, and are rejected by the test below."""
    parts = module.split(".")
    if parts[0] == "mvtrack" and len(parts) > 1 and parts[1] in OURS - {"mvtrack"}:
        return parts[1]
    return parts[0]


@pytest.mark.parametrize("package", sorted(ALLOWED))
def test_package_imports_only_what_the_design_allows(package):
    bad = {}
    for path in sorted((ROOT / package).rglob("*.py")):
        extra = _imports(path) - ALLOWED[package]
        if extra:
            bad[str(path.relative_to(ROOT))] = sorted(extra)
    assert not bad, f"{package} imports outside its allowed set: {bad}"


def test_no_pickles_on_user_files():
    hits = []
    for package in ALLOWED:
        for path in (ROOT / package).rglob("*.py"):
            text = path.read_text(encoding="utf-8")
            for needle in ("allow_pickle=True", "pickle.load", "yaml.load("):
                if needle in text:
                    hits.append(f"{path.relative_to(ROOT)}: {needle}")
    assert not hits


def test_imports_go_through_the_mvtrack_namespace():
    """``recon``, ``track``, ``eval`` and ``checks`` are other distributions on PyPI: our code
    imports them only as ``mvtrack.recon`` etc. (DESIGN.md section 1)."""
    bare = []
    for path in sorted(ROOT.rglob("*.py")):
        if ".venv" in path.parts or ".git" in path.parts:
            continue
        tree = ast.parse(path.read_text(encoding="utf-8"))
        for node in ast.walk(tree):
            mods = []
            if isinstance(node, ast.Import):
                mods = [a.name for a in node.names]
            elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
                mods = [node.module]
            bare += [f"{path.relative_to(ROOT)}: {m}" for m in mods if m.split(".")[0] in OURS - {"mvtrack"}]
    assert not bare, bare
