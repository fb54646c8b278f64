"""CoACD (Wei et al., SIGGRAPH 2022) run in a child process (the ``coacd`` method).

CoACD can abort the whole interpreter on some inputs and uses OpenMP, so it never runs
in-process: :func:`run_coacd` writes the mesh to a temporary ``.npz`` (no pickle), runs
``python -m objectlib.coacd IN OUT PARAMS_JSON`` with ``OMP_NUM_THREADS=1`` and a timeout,
and reads the parts back from another ``.npz``. CoACD always runs with
``max_convex_hull=-1`` (its own capped merge can trip an assertion and kill the process);
the caller merges to its hull cap. Tree-search effort is reduced from CoACD's defaults
(:data:`MCTS_NODES`, :data:`MCTS_ITERATIONS`) to fit an import time budget.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np

from objectlib.errors import DecompositionError
from planner.meshgen import TriangleMesh

MCTS_NODES = 10
"""CoACD tree-search children per node (CoACD default 20; 10 halves the run time)."""

MCTS_ITERATIONS = 50
"""CoACD tree-search iterations (CoACD default 150)."""

MCTS_MAX_DEPTH = 3
"""CoACD tree-search depth (CoACD default)."""

_REPO_ROOT = Path(__file__).resolve().parent.parent


def run_coacd(mesh: TriangleMesh, threshold: float, preprocess_resolution: int,
              resolution: int, seed: int, timeout: float) -> list[np.ndarray]:
    """Runs CoACD in a child process and returns the raw part vertex arrays [m].

    Args:
        mesh: closed mesh [m].
        threshold: CoACD concavity threshold (fraction of the bounding box diagonal).
        preprocess_resolution: CoACD manifold-preprocessing voxel resolution (used only
            for non-watertight input).
        resolution: CoACD sampling resolution of its Hausdorff metric.
        seed: random seed of the tree search.
        timeout: wall-clock limit [s].

    Raises:
        DecompositionError: the child timed out, crashed or wrote no readable result.
    """
    settings = {"threshold": threshold, "preprocess_resolution": preprocess_resolution,
                "resolution": resolution, "seed": seed}
    with tempfile.TemporaryDirectory(prefix="sdfpack-coacd-") as tmp:
        src, dst = Path(tmp) / "mesh.npz", Path(tmp) / "parts.npz"
        np.savez(src, vertices=mesh.vertices, faces=mesh.faces)
        env = dict(os.environ)
        env["OMP_NUM_THREADS"] = "1"
        env["PYTHONPATH"] = os.pathsep.join(
            p for p in (str(_REPO_ROOT), env.get("PYTHONPATH", "")) if p
        )
        cmd = [sys.executable, "-m", "objectlib.coacd", str(src), str(dst),
               json.dumps(settings)]
        try:
            proc = subprocess.run(cmd, env=env, cwd=str(_REPO_ROOT), capture_output=True,
                                  text=True, timeout=timeout, check=False)
        except subprocess.TimeoutExpired:
            raise DecompositionError(
                f"CoACD did not finish within the {timeout:g} s timeout "
                f"(mesh with {len(mesh.faces)} faces, threshold {threshold:g})"
            ) from None
        if proc.returncode != 0:
            tail = (proc.stderr or proc.stdout or "").strip().splitlines()[-5:]
            raise DecompositionError(
                f"CoACD child process failed with exit code {proc.returncode}"
                + (": " + " | ".join(tail) if tail else " (no output)")
            )
        try:
            with np.load(dst, allow_pickle=False) as data:
                count = int(data["count"])
                parts = [np.asarray(data[f"v{k}"], dtype=np.float64) for k in range(count)]
        except (OSError, KeyError, ValueError) as exc:
            raise DecompositionError(f"CoACD child process wrote no readable result: {exc}"
                                     ) from None
    return parts


def _die_with_parent() -> None:
    """Asks Linux to kill this child if the parent dies (no orphaned CoACD runs)."""
    if not sys.platform.startswith("linux"):
        return
    try:
        import ctypes
        import signal

        libc = ctypes.CDLL(None, use_errno=True)
        libc.prctl(1, int(signal.SIGKILL), 0, 0, 0)  # PR_SET_PDEATHSIG
    except (OSError, AttributeError):
        return
    if os.getppid() == 1:  # the parent already died before prctl
        os._exit(1)


def _child_main(argv: list[str]) -> int:
    """Child entry point: ``IN.npz OUT.npz SETTINGS_JSON``; writes ``count`` and ``v<k>``."""
    _die_with_parent()
    import coacd

    src, dst, raw = argv
    settings = json.loads(raw)
    with np.load(src, allow_pickle=False) as data:
        vertices = np.asarray(data["vertices"], dtype=np.float64)
        faces = np.asarray(data["faces"], dtype=np.int64)
    watertight = TriangleMesh(vertices, faces).is_watertight()
    coacd.set_log_level("error")
    parts = coacd.run_coacd(
        coacd.Mesh(vertices, faces),
        threshold=float(settings["threshold"]),
        max_convex_hull=-1,
        # CoACD's "auto" check voxel-remeshes some closed scans (slower, fattens thin walls)
        preprocess_mode="off" if watertight else "on",
        preprocess_resolution=int(settings["preprocess_resolution"]),
        resolution=int(settings["resolution"]),
        mcts_nodes=MCTS_NODES,
        mcts_iterations=MCTS_ITERATIONS,
        mcts_max_depth=MCTS_MAX_DEPTH,
        pca=False,
        merge=True,
        decimate=False,
        extrude=False,
        seed=int(settings["seed"]),
    )
    out: dict[str, np.ndarray] = {"count": np.array(len(parts))}
    for k, (v, _) in enumerate(parts):
        out[f"v{k}"] = np.asarray(v, dtype=np.float64)
    np.savez(dst, **out)
    return 0


if __name__ == "__main__":
    sys.exit(_child_main(sys.argv[1:]))
