"""Reading ``.npz`` archives that may be damaged or hostile: moved to :mod:`planner.npzfile`
(the object cache and the sequence files read arrays too); re-exported here for the run
directory's loaders."""

from planner.npzfile import (
    MAX_MEMBER_BYTES,
    NUMERIC_KINDS,
    ArraySpec,
    NpzContents,
    NpzProblem,
    check_array,
    read_npy,
    read_npz,
)

__all__ = ["MAX_MEMBER_BYTES", "NUMERIC_KINDS", "ArraySpec", "NpzContents", "NpzProblem",
           "check_array", "read_npy", "read_npz"]
