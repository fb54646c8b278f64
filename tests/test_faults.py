"""Fault injection with the real simulator, renderer and file system: a physics blow-up
(settling, or while the arm carries the object), an IK failure, a renderer that cannot
start and a full disk. Each fault ends as that step's recorded failure or as a one-line
error with exit status 2 and only whole files, and a rerun (``--resume`` where it applies)
gives the same run as one without the fault.

The hooks: ``SDFPACK_TWIN_FAULT`` (:data:`twin.physics.TWIN_FAULT_ENV`) and
``SDFPACK_WRITE_FAULT`` (:data:`planner.fileio.WRITE_FAULT_ENV`); the renderer fails for
real (an unknown or display-less ``MUJOCO_GL``).
"""

from __future__ import annotations

import errno
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from planner.fileio import (
    WRITE_FAULT_ENV,
    atomic_path,
    atomic_write,
    atomic_write_bytes,
    remove_stale_temporaries,
)
from sdfpack.cli import main
from twin.physics import TWIN_FAULT_ENV
from twin.runlog import read_run

ROOT = Path(__file__).parents[1]
TINY = ["--container", "0.16x0.16x0.12"]


def pack(out: Path, *extra: str, length: int = 4, mode: str = "physics") -> list[str]:
    """``pack`` argv of a tiny run of the built-in objects."""
    return ["pack", "--mode", mode, "--length", str(length), *TINY, "--out", str(out), *extra]


def decisions(run_dir: Path) -> list:
    """What each step chose and how it ended."""
    return [(s["placement"], s["success"], s["failed_objects"]) for s in read_run(run_dir).steps]


def whole(run_dir: Path) -> None:
    """Asserts the run directory holds only whole files: no temporary left, and every file
    its ``run.json`` lists loads through its validating loader."""
    assert not [p for p in run_dir.rglob(".*") if p.is_file()], "a temporary file is left"
    data = read_run(run_dir)
    data.check_steps()
    listed = {data.step_file(i).name for i in range(len(data.steps))}
    assert {p.name for p in (run_dir / "steps").glob("*.npz")} == listed


def cli(*argv: str, env: dict[str, str] | None = None) -> subprocess.CompletedProcess:
    """``sdfpack ARGV`` in a process of its own (environment ``env`` on top of this one)."""
    return subprocess.run([sys.executable, "-m", "sdfpack.cli", *argv],
                          env={**os.environ, "PYTHONPATH": str(ROOT), **(env or {})},
                          capture_output=True, text=True, timeout=300)


@pytest.fixture(scope="module")
def physics_run(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A tiny physics run without faults."""
    out = tmp_path_factory.mktemp("faults") / "physics"
    assert main(pack(out)) == 0
    return out


def test_a_physics_blow_up_is_that_steps_failure_and_nothing_diverged_is_written(
        physics_run: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    out = tmp_path / "blowup"
    monkeypatch.setenv(TWIN_FAULT_ENV, "blowup:1")
    assert main(pack(out)) == 0
    steps = read_run(out).steps
    assert not steps[1]["success"] and "diverged" in steps[1]["execution"]["error"]
    assert "BADQVEL" in steps[1]["execution"]["error"]
    assert steps[1]["execution"]["stable"] is False
    assert [s["success"] for s in steps[2:]] == [True] * (len(steps) - 2)  # it went on
    assert decisions(out)[:1] == decisions(physics_run)[:1]
    whole(out)
    data = read_run(out)
    before, after = (data.step_arrays(1)[k] for k in ("heightmap_before", "heightmap_after"))
    np.testing.assert_allclose(after, before, atol=1e-4)  # the scene was put back
    trajectory = data.trajectory()
    assert np.isfinite(trajectory.qpos).all()  # no frame of the diverged settle
    assert (np.diff(trajectory.time) > 0).all()

    monkeypatch.delenv(TWIN_FAULT_ENV)  # the same command again, without the fault
    assert main(pack(out)) == 0
    assert decisions(out) == decisions(physics_run)
    whole(out)


def test_an_ik_failure_sets_the_placement_aside_and_the_episode_goes_on(
        tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    out = tmp_path / "robot"
    monkeypatch.setenv(TWIN_FAULT_ENV, "unreachable:1")
    assert main(pack(out, mode="robot", length=3)) == 0
    steps = read_run(out).steps
    failed = steps[1]["execution"]
    assert not steps[1]["success"] and failed["reachable"] is False
    assert failed["error"] == "set aside: no candidate pose has room and is reachable"
    assert steps[0]["success"] and steps[2]["success"]
    assert read_run(out).run["status"] == "finished"
    whole(out)

    monkeypatch.delenv(TWIN_FAULT_ENV)
    assert main(pack(out, mode="robot", length=3)) == 0
    assert [s["success"] for s in read_run(out).steps] == [True, True, True]
    whole(out)


def test_a_blow_up_while_the_arm_carries_the_object_puts_the_scene_back(
        tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    out = tmp_path / "arm"
    monkeypatch.setenv(TWIN_FAULT_ENV, "armblowup:1")
    assert main(pack(out, mode="robot", length=2)) == 0
    data = read_run(out)
    failed = data.steps[1]["execution"]
    assert data.steps[0]["success"] and not data.steps[1]["success"]
    assert "diverged" in failed["error"] and "put back" in failed["error"]
    before, after = (data.step_arrays(1)[k] for k in ("heightmap_before", "heightmap_after"))
    np.testing.assert_allclose(after, before, atol=2e-3)  # the first object stays where it was
    assert np.isfinite(data.trajectory().qpos).all()  # no frame of the diverged motion
    whole(out)

    monkeypatch.delenv(TWIN_FAULT_ENV)
    assert main(pack(out, mode="robot", length=2)) == 0
    assert [s["success"] for s in read_run(out).steps] == [True, True]
    whole(out)


@pytest.mark.parametrize("backend", ["bogus", pytest.param("glx", marks=pytest.mark.slow)])
def test_a_renderer_that_cannot_start_is_one_line_and_writes_nothing(
        physics_run: Path, tmp_path: Path, backend: str) -> None:
    env = {"MUJOCO_GL": backend, "DISPLAY": "", "WAYLAND_DISPLAY": ""}
    problem = "MUJOCO_GL" if backend == "bogus" else "cannot create the MuJoCo offscreen"
    video = tmp_path / "demo.mp4"
    listing = sorted(p.name for p in physics_run.rglob("*") if p.name != "log.txt")

    record = cli("record", str(physics_run), "-o", str(video), "--size", "160x120", env=env)
    packed = cli(*pack(tmp_path / "run"), env=env)

    for done in (record, packed):
        assert done.returncode == 2, done.stderr
        lines = done.stderr.strip().splitlines()
        assert len(lines) == 1 and problem in lines[0], done.stderr
    assert not video.exists() and not (tmp_path / "run").exists()
    assert sorted(p.name for p in tmp_path.iterdir()) == []
    assert sorted(p.name for p in physics_run.rglob("*") if p.name != "log.txt") == listing


@pytest.mark.parametrize("where", ["steps/0002.npz", "metrics.json"])
def test_a_full_disk_is_one_line_and_resume_completes_the_run(
        tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str],
        where: str) -> None:
    full, out = tmp_path / "full", tmp_path / "out"
    assert main(pack(full, mode="geometric", length=5)) == 0
    capsys.readouterr()
    monkeypatch.setenv(WRITE_FAULT_ENV, f"ENOSPC:{where}")
    assert main(pack(out, mode="geometric", length=5)) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "No space left on device" in err[0], err
    assert Path(where).name in err[0]
    whole(out)
    assert read_run(out).run["status"] == "running"
    assert "No space left on device" in (out / "log.txt").read_text()

    monkeypatch.delenv(WRITE_FAULT_ENV)  # space is back
    assert main(["pack", "--resume", "--out", str(out)]) == 0
    assert decisions(out) == decisions(full)
    assert read_run(out).run["status"] == "finished"
    a, b = read_run(out).metrics, read_run(full).metrics
    assert {k: v for k, v in a.items() if not k.startswith("time") and k != "wall_time"} == \
        {k: v for k, v in b.items() if not k.startswith("time") and k != "wall_time"}
    whole(out)


def test_the_atomic_writer_checks_free_space_before_writing(tmp_path: Path) -> None:
    written = []
    with pytest.raises(OSError) as caught:
        atomic_write(tmp_path / "big.bin", written.append, size=10 ** 18)
    assert caught.value.errno == errno.ENOSPC and caught.value.filename == str(tmp_path /
                                                                                "big.bin")
    assert "MB to write" in caught.value.strerror and "free" in caught.value.strerror
    assert written == [] and list(tmp_path.iterdir()) == []


def test_atomic_outputs_get_the_permissions_of_a_plainly_created_file(tmp_path: Path) -> None:
    """Temporary files start private (0o600); what the writers rename into place is readable
    as any new file here (the umask's mode), not left private."""
    plain = tmp_path / "plain.txt"
    plain.write_bytes(b"x")
    expected = plain.stat().st_mode & 0o777
    atomic_write_bytes(tmp_path / "written.json", b"{}")
    with atomic_path(tmp_path / "video.mp4") as tmp:
        tmp.write_bytes(b"frames")
    for name in ("written.json", "video.mp4"):
        assert (tmp_path / name).stat().st_mode & 0o777 == expected, name
    assert expected != 0o600  # the umask here is not 077, so the check can fail


def test_temporaries_of_killed_writers_are_removed_and_live_ones_kept(tmp_path: Path) -> None:
    gone = subprocess.run([sys.executable, "-c", "import os; print(os.getpid())"],
                          capture_output=True, text=True, check=True)
    dead = tmp_path / f".run.json.{gone.stdout.strip()}-abcd1234.tmp"
    mine = tmp_path / f".demo.{os.getpid()}-abcd1234.mp4"
    other = tmp_path / ".notes.txt"
    for path in (dead, mine, other):
        path.write_text("x")
    assert remove_stale_temporaries(tmp_path) == [dead]
    assert sorted(p.name for p in tmp_path.iterdir()) == sorted([mine.name, other.name])


def test_view_binds_to_loopback_unless_allowed(tmp_path: Path,
                                               capsys: pytest.CaptureFixture[str]) -> None:
    from rich.console import Console

    from sdfpack.hosts import check_host

    assert main(["view", str(tmp_path), "--host", "0.0.0.0"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert err == ["sdfpack view: error: --host: 0.0.0.0 is not a loopback address; add "
                   "--allow-remote to serve other machines"]
    assert main(["pack", "--view", "--host", "10.1.2.3", "--out", str(tmp_path / "r")]) == 2
    assert "--allow-remote" in capsys.readouterr().err
    assert not (tmp_path / "r").exists()
    console = Console(record=True, width=200)
    check_host("0.0.0.0", True, console, "see the run")
    assert "warning: serving on 0.0.0.0: anyone who reaches it can see the run" in \
        console.export_text()
    check_host("127.0.0.1", False, console)
    check_host("localhost", False, console)
    assert main(["view", str(tmp_path / "none"), "--host", "0.0.0.0", "--allow-remote",
                 "--port", "0"]) == 2  # past the host check: the missing run is the error
    assert "not a run directory" in capsys.readouterr().err
