"""Seeded sequences and their JSON / .npy file formats."""

from __future__ import annotations

import json
from collections import Counter

import numpy as np
import pytest

from planner.errors import InvalidInputError, UnknownNameError
from planner.sequences import (
    DEFAULT_LENGTH,
    SequenceSet,
    generate_sequences,
    load_sequences,
    save_sequences,
)

NAMES = ["mug", "banana", "can", "box", "apple"]


def test_generate_is_seeded_and_reproducible():
    a = generate_sequences(NAMES, cases=4, length=30, seed=7)
    b = generate_sequences(list(reversed(NAMES)), cases=4, length=30, seed=7)
    c = generate_sequences(NAMES, cases=4, length=30, seed=8)
    assert a == b  # the input order of the names does not matter
    assert a.sequences != c.sequences
    assert a.seed == 7
    assert a.objects == tuple(sorted(NAMES))
    assert len(a.sequences) == 4 and all(len(s) == 30 for s in a.sequences)
    assert all(n in NAMES for s in a.sequences for n in s)
    assert len(set(a.sequences)) == 4  # cases differ from each other


def test_case_independent_of_number_of_cases():
    few = generate_sequences(NAMES, cases=3, length=20, seed=11)
    many = generate_sequences(NAMES, cases=9, length=20, seed=11)
    assert many.sequences[:3] == few.sequences
    assert generate_sequences(NAMES, cases=1, length=20, seed=11).sequences[0] == \
        few.sequences[0]


def test_generate_defaults_and_duplicates():
    s = generate_sequences(["b", "a", "b"], cases=2)
    assert s.objects == ("a", "b")
    assert all(len(seq) == DEFAULT_LENGTH == 80 for seq in s.sequences)


def test_generate_is_roughly_uniform():
    s = generate_sequences(["a", "b", "c"], cases=30, length=100, seed=0)
    counts = Counter(n for seq in s.sequences for n in seq)
    assert sum(counts.values()) == 3000
    assert all(850 < v < 1150 for v in counts.values()), counts


@pytest.mark.parametrize(("args", "match"), [
    (([], 1, 5), "empty"),
    ((NAMES, 0, 5), "positive"),
    ((NAMES, 2, 0), "positive"),
    ((NAMES, -1, 5), "positive"),
])
def test_generate_rejects_bad_arguments(args, match):
    with pytest.raises(InvalidInputError, match=match):
        generate_sequences(*args)


# --------------------------------------------------------------------------- round trips


def test_json_round_trip(tmp_path):
    original = generate_sequences(NAMES, cases=5, length=12, seed=3)
    path = tmp_path / "sub" / "seq.json"
    save_sequences(original, path)
    assert load_sequences(path) == original
    data = json.loads(path.read_text())
    assert data == {"seed": 3, "objects": sorted(NAMES),
                    "sequences": [list(s) for s in original.sequences]}
    assert [p.name for p in path.parent.iterdir()] == ["seq.json"]  # no temp file left


def test_npy_round_trip(tmp_path):
    original = generate_sequences(NAMES, cases=4, length=9, seed=5)
    path = tmp_path / "seq.npy"
    save_sequences(original, path)
    ids = np.load(path, allow_pickle=False)
    assert ids.shape == (4, 9) and np.issubdtype(ids.dtype, np.integer)
    names = sorted(NAMES)
    assert [[names[i] for i in row] for row in ids] == [list(s) for s in original.sequences]
    loaded = load_sequences(path, objects=NAMES)
    assert loaded.sequences == original.sequences
    assert loaded.objects == original.objects
    assert [p.name for p in tmp_path.iterdir()] == ["seq.npy"]


def test_npy_round_trip_with_unsorted_objects(tmp_path):
    original = SequenceSet(seed=0, objects=("mug", "apple"),
                           sequences=(("mug", "apple", "mug"),))
    path = tmp_path / "seq.npy"
    save_sequences(original, path)
    assert load_sequences(path, objects=["mug", "apple"]).sequences == original.sequences


def test_npy_save_ragged_sequences_is_a_clear_error(tmp_path):
    ragged = SequenceSet(seed=0, objects=("a", "b"), sequences=(("a", "b"), ("a",)))
    with pytest.raises(InvalidInputError):
        save_sequences(ragged, tmp_path / "s.npy")


def test_json_without_objects_infers_them(tmp_path):
    path = tmp_path / "s.json"
    path.write_text(json.dumps({"sequences": [["b", "a"], ["c"]]}))
    loaded = load_sequences(path)
    assert loaded.objects == ("a", "b", "c")
    assert loaded.seed == 0
    assert loaded.sequences == (("b", "a"), ("c",))


def test_save_overwrites_atomically(tmp_path):
    path = tmp_path / "s.json"
    save_sequences(generate_sequences(NAMES, 1, 3, seed=0), path)
    second = generate_sequences(NAMES, 2, 3, seed=1)
    save_sequences(second, path)
    assert load_sequences(path) == second
    assert len(list(tmp_path.iterdir())) == 1


# --------------------------------------------------------------------------- bad files


def _write(tmp_path, content, name="s.json"):
    path = tmp_path / name
    if isinstance(content, bytes):
        path.write_bytes(content)
    else:
        path.write_text(content if isinstance(content, str) else json.dumps(content))
    return path


def test_missing_file(tmp_path):
    with pytest.raises(InvalidInputError, match=r"nope\.json: does not exist"):
        load_sequences(tmp_path / "nope.json")
    with pytest.raises(InvalidInputError):
        load_sequences(tmp_path)  # a directory


@pytest.mark.parametrize("content", [
    "{not json", "", b"\xff\xfe\x00garbage", "[1, 2",
])
def test_not_json(tmp_path, content):
    with pytest.raises(InvalidInputError, match="JSON"):
        load_sequences(_write(tmp_path, content))


@pytest.mark.parametrize(("content", "field"), [
    ([["a"]], "top level"),
    ("42", "top level"),
    ({"seed": "1", "sequences": [["a"]]}, "seed"),
    ({"seed": 1.5, "sequences": [["a"]]}, "seed"),
    ({"seed": True, "sequences": [["a"]]}, "seed"),
    ({"seed": 1}, "sequences"),
    ({"sequences": "abc"}, "sequences"),
    ({"sequences": [["a", 3]]}, "sequences"),
    ({"sequences": ["ab"]}, "sequences"),
    ({"sequences": [["a"]], "objects": "a"}, "objects"),
    ({"sequences": [["a"]], "objects": ["a", 1]}, "objects"),
])
def test_wrong_field_types(tmp_path, content, field):
    with pytest.raises(InvalidInputError, match=field):
        load_sequences(_write(tmp_path, content))


def test_unknown_names_in_json(tmp_path):
    path = _write(tmp_path, {"objects": ["a", "b"], "sequences": [["a", "zebra", "b"]]})
    with pytest.raises(InvalidInputError, match="zebra"):
        load_sequences(path)


def test_npy_requires_object_set(tmp_path):
    path = tmp_path / "s.npy"
    np.save(path, np.zeros((2, 3), dtype=np.int64))
    with pytest.raises(InvalidInputError, match="object set"):
        load_sequences(path)


@pytest.mark.parametrize("array", [
    np.array([[0, 5]]),
    np.array([[0, -1]]),
    np.array([[len(NAMES)]]),
])
def test_npy_out_of_range(tmp_path, array):
    path = tmp_path / "s.npy"
    np.save(path, array.astype(np.int32))
    with pytest.raises(InvalidInputError, match="out of range"):
        load_sequences(path, objects=NAMES)


@pytest.mark.parametrize("array", [
    np.zeros((2, 3), dtype=np.float64),
    np.zeros(4, dtype=np.int64),
    np.zeros((2, 2, 2), dtype=np.int64),
    np.zeros((2, 3), dtype=bool),
    np.array([["a", "b"]]),
])
def test_npy_wrong_dtype_or_rank(tmp_path, array):
    path = tmp_path / "s.npy"
    np.save(path, array)
    with pytest.raises(InvalidInputError, match="2-D integer"):
        load_sequences(path, objects=NAMES)


def test_npy_object_dtype_is_refused_without_pickle(tmp_path, monkeypatch):
    path = tmp_path / "s.npy"
    np.save(path, np.array([[0, 1]], dtype=object), allow_pickle=True)
    calls = []
    real_load = np.load

    def spy(*args, **kwargs):
        calls.append(kwargs.get("allow_pickle", False))
        return real_load(*args, **kwargs)

    monkeypatch.setattr(np, "load", spy)
    with pytest.raises(InvalidInputError):
        load_sequences(path, objects=NAMES)
    assert not any(calls)  # never loaded with allow_pickle=True (read_npy: not at all)


def test_npy_garbage_file(tmp_path):
    path = _write(tmp_path, b"this is not an npy file at all", name="s.npy")
    with pytest.raises(InvalidInputError, match="npy"):
        load_sequences(path, objects=NAMES)


def test_npy_empty_file(tmp_path):
    path = _write(tmp_path, b"", name="s.npy")
    with pytest.raises(InvalidInputError):
        load_sequences(path, objects=NAMES)


# --------------------------------------------------------------------------- resolve


def test_resolve(make_box):
    shapes = {n: make_box(2, 2, 0.02, name=n) for n in NAMES}
    s = generate_sequences(NAMES, cases=3, length=6, seed=1)
    resolved = s.resolve(shapes, 2)
    assert [o.name for o in resolved] == list(s.sequences[2])
    assert all(o is shapes[o.name] for o in resolved)


def test_resolve_unknown_name(make_box):
    shapes = {n: make_box(2, 2, 0.02, name=n) for n in ["apple", "box"]}
    s = SequenceSet(seed=0, objects=("apple", "kiwi"), sequences=(("apple", "kiwi"),))
    with pytest.raises(UnknownNameError) as info:
        s.resolve(shapes, 0)
    message = str(info.value)
    assert "'kiwi'" in message and "apple" in message and "box" in message


@pytest.mark.parametrize("case", [-1, 3, 100])
def test_resolve_case_out_of_range(make_box, case):
    shapes = {n: make_box(2, 2, 0.02, name=n) for n in NAMES}
    s = generate_sequences(NAMES, cases=3, length=4)
    with pytest.raises(InvalidInputError, match="out of range"):
        s.resolve(shapes, case)
