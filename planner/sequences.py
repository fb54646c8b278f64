"""Seeded object sequences and their portable file formats.

A sequence file is JSON, ``{"seed": int, "objects": [name, ...], "sequences": [[name, ...]]}``
(names refer to the object set in use), or a ``.npy`` integer array ``[cases, length]`` of
indices into the sorted object names, loaded without pickle; :func:`load_sequences` validates
either and names the file in every error (:class:`planner.errors.InputFileError`).
"""

from __future__ import annotations

import json
import os
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from planner.errors import InputFileError, InvalidInputError, UnknownNameError
from planner.fileio import atomic_write, atomic_write_bytes
from planner.inputfiles import json_type, read_json, shown
from planner.npzfile import NpzProblem, read_npy
from planner.shapes import ObjectShape

DEFAULT_LENGTH = 80
"""Objects per sequence in the paper's protocol."""


@dataclass(frozen=True)
class SequenceSet:
    """Packing cases: each a list of object names drawn from ``objects``."""

    seed: int
    objects: tuple[str, ...]
    sequences: tuple[tuple[str, ...], ...]

    def to_dict(self) -> dict:
        """JSON-ready form (the sequence file format)."""
        return {
            "seed": self.seed,
            "objects": list(self.objects),
            "sequences": [list(s) for s in self.sequences],
        }

    def resolve(self, shapes: Mapping[str, ObjectShape], case: int) -> list[ObjectShape]:
        """Turns case ``case`` into object shapes.

        Raises:
            InvalidInputError: the case index is out of range.
            UnknownNameError: a name is not in ``shapes``.
        """
        if not 0 <= case < len(self.sequences):
            raise InvalidInputError(
                f"sequence index {case} out of range: "
                f"the file holds {len(self.sequences)} sequences"
            )
        missing = [n for n in self.sequences[case] if n not in shapes]
        if missing:
            raise UnknownNameError("object", missing[0], shapes)
        return [shapes[n] for n in self.sequences[case]]


def generate_sequences(
    objects: Sequence[str], cases: int, length: int = DEFAULT_LENGTH, seed: int = 0
) -> SequenceSet:
    """Draws ``cases`` sequences of ``length`` objects uniformly (with replacement).

    Case ``i`` depends only on ``seed`` and ``i``, so subsets of a benchmark agree.
    """
    names = tuple(sorted(set(objects)))
    if not names:
        raise InvalidInputError("cannot draw sequences from an empty object set")
    if cases < 1 or length < 1:
        raise InvalidInputError(f"cases and length must be positive, got {cases} and {length}")
    sequences = []
    for case in range(cases):
        rng = np.random.default_rng([seed, case])
        sequences.append(tuple(names[i] for i in rng.integers(0, len(names), size=length)))
    return SequenceSet(seed=seed, objects=names, sequences=tuple(sequences))


def save_sequences(sequence_set: SequenceSet, path: str | os.PathLike) -> None:
    """Writes a sequence file atomically (JSON, or .npy of indices into the sorted names).

    Raises:
        InvalidInputError: ``.npy`` asked for sequences of different lengths.
    """
    path = Path(path)
    if path.suffix == ".npy" and len({len(s) for s in sequence_set.sequences}) > 1:
        raise InvalidInputError(
            f"cannot write '{path}': .npy needs sequences of one length; use a .json file"
        )
    if path.suffix == ".npy":  # indices into the sorted names, as load_sequences reads
        index = {n: i for i, n in enumerate(sorted(sequence_set.objects))}
        ids = np.array([[index[n] for n in s] for s in sequence_set.sequences], dtype=np.int32)
        atomic_write(path, lambda handle: np.save(handle, ids, allow_pickle=False))
    else:
        atomic_write_bytes(path, json.dumps(sequence_set.to_dict(), indent=1).encode())


MAX_SEQUENCE_BYTES = 64 * 2**20
"""Largest sequence file read [bytes] (1000 sequences of 80 names are about 2 MB)."""

MAX_SEED = 2**64 - 1
"""Largest seed of a sequence file (seeds feed :class:`numpy.random.SeedSequence`)."""


def load_sequences(path: str | os.PathLike, objects: Sequence[str] | None = None) -> SequenceSet:
    """Reads a sequence file: JSON, or a ``.npy`` integer array of indices (never unpickled).

    Args:
        path: JSON sequence file, or ``.npy`` integer array ``[cases, length]`` of indices.
        objects: object names the ``.npy`` indices refer to (sorted); required for ``.npy``.

    Raises:
        InputFileError: a missing, damaged or malformed file (``PATH: problem``): not JSON,
            wrong field types, no sequence or an empty one, a name not listed in
            ``objects``, a negative or huge seed; for ``.npy`` a damaged array, not 2-D
            integers, an index out of range.
    """
    path = Path(path)
    if path.suffix == ".npy":
        return _load_npy(path, objects)
    data = read_json(path, MAX_SEQUENCE_BYTES)
    if not isinstance(data, dict):
        raise InputFileError(path, f"top level must be an object with 'sequences', got "
                                   f"{json_type(data)}")
    seed = data.get("seed", 0)
    names = data.get("objects")
    seqs = data.get("sequences")
    if not isinstance(seed, int) or isinstance(seed, bool) or not 0 <= seed <= MAX_SEED:
        raise InputFileError(path, f"seed: must be an integer in [0, 2^64), got {shown(seed)}")
    if not isinstance(seqs, list) or not all(
        isinstance(s, list) and all(isinstance(n, str) for n in s) for s in seqs
    ):
        raise InputFileError(path, f"sequences: must be a list of lists of names, got "
                                   f"{shown(seqs)}")
    if not seqs:
        raise InputFileError(path, "sequences: holds no sequence")
    empty = next((i for i, s in enumerate(seqs) if not s), None)
    if empty is not None:
        raise InputFileError(path, f"sequences.{empty}: is empty (a sequence names one or "
                                   "more objects)")
    if names is None:
        names = sorted({n for s in seqs for n in s})
    if not isinstance(names, list) or not all(isinstance(n, str) for n in names):
        raise InputFileError(path, f"objects: must be a list of names, got {shown(names)}")
    unknown = sorted({n for s in seqs for n in s} - set(names))
    if unknown:
        raise InputFileError(path, f"sequences name objects not listed in 'objects': "
                                   f"{', '.join(shown(n, 40) for n in unknown[:5])}")
    return SequenceSet(seed=seed, objects=tuple(names), sequences=tuple(tuple(s) for s in seqs))


def _load_npy(path: Path, objects: Sequence[str] | None) -> SequenceSet:
    if objects is None:
        raise InputFileError(path, "holds indices: an object set is needed")
    try:
        ids = read_npy(path)
    except NpzProblem as exc:
        raise InputFileError(path, str(exc)) from None
    if ids.ndim != 2 or ids.dtype.kind not in "iu":
        raise InputFileError(path, f"expected a 2-D integer array [cases, length], got "
                                   f"{ids.dtype} {ids.shape}")
    if ids.shape[0] == 0 or ids.shape[1] == 0:
        raise InputFileError(path, f"holds no sequence (shape {ids.shape})")
    names = tuple(sorted(objects))
    if ids.min() < 0 or ids.max() >= len(names):
        raise InputFileError(path, f"object index out of range 0..{len(names) - 1}: "
                                   f"{int(ids.min())}..{int(ids.max())}")
    return SequenceSet(
        seed=0, objects=names, sequences=tuple(tuple(names[i] for i in row) for row in ids)
    )
