"""Property tests: random broken meshes and manifests never crash an import.

Every object either imports or is skipped with a reason naming it; the rest still import.
"""

from __future__ import annotations

import json
import tempfile
from pathlib import Path

import numpy as np
import trimesh
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from objectlib.cache import ObjectCache
from objectlib.pipeline import import_folder
from objectlib.records import ImportOptions
from planner.errors import InvalidInputError

OPTIONS = ImportOptions(decompose=False)
SETTINGS = settings(max_examples=25, deadline=None,
                    suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large])

_numbers = st.one_of(
    st.floats(allow_nan=True, allow_infinity=True, width=32),
    st.floats(min_value=-0.2, max_value=0.2),
    st.floats(min_value=-300.0, max_value=300.0),
)


@st.composite
def obj_text(draw) -> str:
    """OBJ text with random vertices (NaN, huge, tiny) and faces (some out of range)."""
    n = draw(st.integers(0, 12))
    lines = [f"v {draw(_numbers)} {draw(_numbers)} {draw(_numbers)}" for _ in range(n)]
    for _ in range(draw(st.integers(0, 16))):
        idx = draw(st.lists(st.integers(-2, n + 2), min_size=3, max_size=3))
        lines.append("f " + " ".join(str(i) for i in idx))
    if draw(st.booleans()):
        lines.insert(draw(st.integers(0, len(lines))), draw(st.text(max_size=20)))
    return "\n".join(lines) + "\n"


def _good(folder: Path) -> None:
    trimesh.creation.box(extents=(0.05, 0.04, 0.03)).export(folder / "good.obj")


def _check(folder: Path, cache: Path, broken: set[str]) -> None:
    summary = import_folder(folder, OPTIONS, ObjectCache(cache))
    assert "good" in summary.objects
    skipped = {s.name: s for s in summary.skipped}
    assert set(summary.objects) | set(skipped) >= broken | {"good"}
    for s in skipped.values():
        assert s.reason and s.name in s.message()
    # nothing half-written: each cache entry is complete and belongs to an imported object
    metas = list(cache.glob("??/*/meta.json"))
    assert len(metas) == len(summary.objects)
    assert all((m.parent / "arrays.npz").is_file() for m in metas)


@SETTINGS
@given(texts=st.lists(obj_text(), min_size=1, max_size=3),
       raw=st.binary(max_size=200), stl=st.booleans())
def test_random_broken_meshes_are_skipped_with_reasons(texts: list[str], raw: bytes,
                                                       stl: bool) -> None:
    with tempfile.TemporaryDirectory() as tmp:
        folder = Path(tmp) / "in"
        folder.mkdir()
        _good(folder)
        names = set()
        for i, text in enumerate(texts):
            (folder / f"rand{i}.obj").write_text(text)
            names.add(f"rand{i}")
        (folder / ("bytes.stl" if stl else "bytes.ply")).write_bytes(raw)
        names.add("bytes")
        _check(folder, Path(tmp) / "cache", names)


# JSON has no NaN or Infinity: a manifest holding one is not JSON, a whole-document problem
# (tests/test_inputfiles_fuzz.py), so the documents drawn here hold finite numbers only.
_json = st.recursive(
    st.one_of(st.none(), st.booleans(), st.integers(-5, 5),
              st.floats(allow_nan=False, allow_infinity=False),
              st.text(max_size=8)),
    lambda inner: st.one_of(st.lists(inner, max_size=4),
                            st.dictionaries(st.text(max_size=6), inner, max_size=3)),
    max_leaves=8,
)

_record = st.fixed_dictionaries(
    {"name": st.one_of(st.text(min_size=1, max_size=8), _json),
     "file": st.one_of(st.sampled_from(["good.obj", "missing.obj", "", "../x.obj"]), _json)},
    optional={k: st.one_of(_json, st.floats(-2, 2)) for k in
              ("scale", "mass", "density", "upright", "color_rgb")},
)


@SETTINGS
@given(records=st.lists(st.one_of(_record, _json), max_size=5))
def test_random_manifests_never_crash(records: list) -> None:
    with tempfile.TemporaryDirectory() as tmp:
        folder = Path(tmp) / "in"
        folder.mkdir()
        _good(folder)
        good = {"name": "good", "file": "good.obj"}
        (folder / "manifest.json").write_text(json.dumps([good, *records]))
        try:
            summary = import_folder(folder, OPTIONS, ObjectCache(Path(tmp) / "cache"))
        except InvalidInputError as exc:  # only a whole-manifest problem may raise
            raise AssertionError(f"a per-record problem escaped: {exc}") from None
        assert "good" in summary.objects or any(s.name == "good" for s in summary.skipped)
        for s in summary.skipped:
            assert s.reason
        assert all(np.isfinite(o.mass) and o.mass > 0 for o in summary.objects.values())
