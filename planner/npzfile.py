"""Reading ``.npz`` archives and ``.npy`` files that may be damaged or hostile, and checking
their arrays.

:func:`read_npz` opens the archive with :mod:`zipfile` itself rather than ``np.load``: a
plain ``.npy`` file, a member that is not an array, an object array (which only a pickle can
hold), a header that declares more data than the member holds or more than
:data:`MAX_MEMBER_BYTES`, trailing bytes and a failed CRC are each refused before any array
is built; :func:`read_npy` reads a lone ``.npy`` file the same way. Every problem is reported
as a :class:`NpzProblem` naming what is wrong; the loaders (the run directory's
:mod:`twin.runfiles`, the object cache, sequence files, depth frames) turn it into their
error, with the file's path.
"""

from __future__ import annotations

import math
import zipfile
from collections.abc import Collection
from dataclasses import dataclass
from pathlib import Path
from typing import BinaryIO

import numpy as np

MAX_MEMBER_BYTES = 2**31
"""Largest array an archive member may declare [bytes] (a step's TSDF is under 1 MB)."""

NUMERIC_KINDS = "biuf"
"""numpy dtype kinds a run directory stores: bool, signed, unsigned, float."""


class NpzProblem(Exception):
    """What is wrong with an archive (the message names no file: the caller adds it)."""


@dataclass(frozen=True)
class NpzContents:
    """An archive read back.

    Attributes:
        names: every array name the archive holds.
        arrays: the arrays read (all, or the ones asked for).
    """

    names: tuple[str, ...]
    arrays: dict[str, np.ndarray]


def read_npz(path: Path, keys: Collection[str] | None = None) -> NpzContents:
    """The arrays of an ``.npz`` archive, never unpickled.

    Args:
        path: the archive.
        keys: read only these members (the ones present); None reads all.

    Raises:
        NpzProblem: missing, empty, truncated or damaged file, a member that is not an array,
            an object array, or an array larger than its member.
    """
    _check_file(Path(path))
    try:
        with zipfile.ZipFile(path) as archive:
            infos = _members(archive)
            wanted = [k for k in infos if keys is None or k in keys]
            return NpzContents(tuple(infos), {k: _read_member(archive, k, infos[k])
                                              for k in wanted})
    except NpzProblem:
        raise
    except Exception as exc:  # whatever zipfile, zlib or numpy raise on damaged bytes
        raise NpzProblem(f"unreadable: not a whole npz archive ({type(exc).__name__}: "
                         f"{exc})") from None


def _members(archive: zipfile.ZipFile) -> dict[str, zipfile.ZipInfo]:
    """Array name -> member; every member must be a ``.npy`` file, named once."""
    members: dict[str, zipfile.ZipInfo] = {}
    for info in archive.infolist():
        if not info.filename.endswith(".npy") or info.is_dir():
            raise NpzProblem(f"member '{info.filename}' is not an array (.npy)")
        key = info.filename[: -len(".npy")]
        if key in members:
            raise NpzProblem(f"array '{key}' is stored twice")
        if info.file_size > MAX_MEMBER_BYTES:
            raise NpzProblem(f"array '{key}' declares {info.file_size} bytes (more than "
                             f"{MAX_MEMBER_BYTES})")
        members[key] = info
    return members


def _read_member(archive: zipfile.ZipFile, key: str, info: zipfile.ZipInfo) -> np.ndarray:
    """One ``.npy`` member: header checked against the member's size before reading data."""
    with archive.open(info) as handle:
        return _read_array(handle, key, info.file_size)


def _read_array(handle: BinaryIO, key: str, available: int) -> np.ndarray:
    """A ``.npy`` stream of ``available`` bytes: magic, header, then exactly the data the
    header declares (an object array, a larger declaration or trailing bytes are refused)."""
    fmt = np.lib.format
    version = fmt.read_magic(handle)
    if version == (1, 0):
        shape, fortran, dtype = fmt.read_array_header_1_0(handle)
    elif version == (2, 0):
        shape, fortran, dtype = fmt.read_array_header_2_0(handle)
    else:
        raise NpzProblem(f"array '{key}' has unsupported .npy version {version}")
    if dtype.hasobject:
        raise NpzProblem(f"array '{key}' is an object array (a pickle): refused")
    count = math.prod(shape)
    size = count * dtype.itemsize
    if size > available - handle.tell():
        raise NpzProblem(f"array '{key}' declares {shape} {dtype} ({size} bytes), more "
                         f"than its {'member' if key else 'file'} holds")
    data = bytearray(handle.read(size))
    if len(data) != size or handle.read(1):
        raise NpzProblem(f"array '{key}' has {len(data)} bytes of data, not {size}")
    array = np.frombuffer(data, dtype=dtype, count=count) if count else np.zeros(0, dtype)
    return array.reshape(shape, order="F" if fortran else "C")


def read_npy(path: Path) -> np.ndarray:
    """The array of a ``.npy`` file, never unpickled (the checks of :func:`read_npz`).

    Raises:
        NpzProblem: missing, empty, truncated or damaged file, an object array, a header
            that declares more data than the file holds, trailing bytes.
    """
    path = Path(path)
    _check_file(path)
    size = path.stat().st_size
    if size > MAX_MEMBER_BYTES:
        raise NpzProblem(f"{size} bytes: larger than {MAX_MEMBER_BYTES}")
    try:
        with path.open("rb") as handle:
            return _read_array(handle, "", size)
    except NpzProblem as exc:
        raise NpzProblem(str(exc).replace("array '' ", "the array ")) from None
    except Exception as exc:  # whatever numpy raises on a damaged header
        raise NpzProblem(f"unreadable: not a whole .npy file ({type(exc).__name__}: "
                         f"{exc})") from None


def _check_file(path: Path) -> None:
    """Refuses a missing path (also one through a regular file), a folder, an empty file."""
    if not path.exists():
        raise NpzProblem("no such file")
    if not path.is_file():
        raise NpzProblem("is not a file")
    if path.stat().st_size == 0:
        raise NpzProblem("empty file (zero bytes)")


@dataclass(frozen=True)
class ArraySpec:
    """What one array of a file must be.

    Attributes:
        kinds: allowed numpy dtype kinds (``"f"`` float, ``"b"`` bool, ``"iu"`` integers).
        ndim: number of dimensions (None: any).
        finite: no NaN and no infinity.
        no_nan: no NaN (infinity allowed, e.g. ``+inf`` for an infeasible cost).
        low: smallest allowed value (None: no bound).
        high: largest allowed value (None: no bound).
    """

    kinds: str
    ndim: int | None
    finite: bool = False
    no_nan: bool = False
    low: float | None = None
    high: float | None = None


def check_array(key: str, array: np.ndarray, spec: ArraySpec) -> None:
    """Checks ``array`` (named ``key``) against ``spec``.

    Raises:
        NpzProblem: wrong dtype kind, dimensions, non-finite or out-of-range values.
    """
    if array.dtype.kind not in spec.kinds or array.dtype.fields is not None:
        raise NpzProblem(f"array '{key}' has dtype {array.dtype}, expected "
                         f"{' or '.join(_KIND_NAMES[k] for k in spec.kinds)}")
    if spec.ndim is not None and array.ndim != spec.ndim:
        raise NpzProblem(f"array '{key}' has shape {array.shape}, expected {spec.ndim} "
                         f"dimensions")
    if array.dtype.kind != "f" or array.size == 0:
        values = array
    else:
        if spec.finite and not np.isfinite(array).all():
            raise NpzProblem(f"array '{key}' holds NaN or infinite values")
        if spec.no_nan and np.isnan(array).any():
            raise NpzProblem(f"array '{key}' holds NaN values")
        values = array[np.isfinite(array)]
    low, high = (float(values.min()), float(values.max())) if values.size else (0.0, 0.0)
    if spec.low is not None and low < spec.low:
        raise NpzProblem(f"array '{key}' holds {low:g}, below {spec.low:g}")
    if spec.high is not None and high > spec.high:
        raise NpzProblem(f"array '{key}' holds {high:g}, above {spec.high:g}")


_KIND_NAMES = {"b": "bool", "i": "int", "u": "unsigned int", "f": "float"}
