"""sdfpack rehearse: a twin-rendered "real" cell's frames in, plan.json out, executed open loop.

The ground truth is a :class:`realcell.synthetic.SyntheticCell` (real MuJoCo, real offscreen
rendering): a 45 x 32 x 20 cm tote with walls leaning 5 deg outwards and a D435-like camera;
its frames carry a D435's noise and its reported camera pose is off by 3 mm and 1 deg.
"""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import mujoco
import numpy as np
import pytest
import yaml

from planner.container import ContainerSpec
from realcell.plan_dir import read_plan
from realcell.synthetic import TOTE, SyntheticCell
from sdfpack.cli import main
from sdfpack.rehearse import builtin_models
from twin.cell import build_cell
from twin.heightfield import add_heightfield, set_heightfield
from twin.sensor_noise import SensorNoise

PRODUCTS = ("cracker_box", "sugar_box", "tea_box", "pudding_box", "juice_box", "soup_can")
IN_TOTE = 2
BUFFER = ("tea_box", "pudding_box", "juice_box")

# Franka's published joint limits, written out here so the test does not trust the code's.
Q_MIN = np.array([-2.8973, -1.7628, -2.8973, -3.0718, -2.8973, -0.0175, -2.8973])
Q_MAX = np.array([2.8973, 1.7628, 2.8973, -0.0698, 2.8973, 3.7525, 2.8973])
DQ_MAX = np.array([2.175, 2.175, 2.175, 2.175, 2.61, 2.61, 2.61])
DDQ_MAX = np.array([15.0, 7.5, 10.0, 12.5, 15.0, 20.0, 20.0])
DDDQ_MAX = np.array([7500.0, 3750.0, 5000.0, 6250.0, 7500.0, 10000.0, 10000.0])


@pytest.fixture(scope="module")
def cell_and_job(tmp_path_factory: pytest.TempPathFactory) -> tuple[SyntheticCell, Path, dict]:
    """The truth cell with two products settled in the tote, and a job rendered from it."""
    models, shapes = builtin_models(PRODUCTS, TOTE)
    cell = SyntheticCell([models[n] for n in PRODUCTS])
    assert cell.fill([shapes[n] for n in PRODUCTS], IN_TOTE) == IN_TOTE
    folder = tmp_path_factory.mktemp("job")
    job = cell.write_job(folder, BUFFER, np.random.default_rng(3), SensorNoise())
    return cell, job, models


@pytest.fixture(scope="module")
def planned(cell_and_job, tmp_path_factory: pytest.TempPathFactory) -> Path:
    """``sdfpack rehearse`` on the job: the output directory."""
    _, job, _ = cell_and_job
    out = tmp_path_factory.mktemp("plan") / "out"
    assert main(["rehearse", str(job), "--out", str(out)]) == 0
    return out


def _job_copy(job: Path, tmp_path: Path) -> Path:
    for f in job.parent.iterdir():
        if f.is_file():
            shutil.copy(f, tmp_path / f.name)
    return tmp_path / job.name


def _edit(job: Path, change) -> None:
    data = yaml.safe_load(job.read_text())
    change(data)
    job.write_text(yaml.safe_dump(data))


def test_the_height_field_is_the_heightmap_seen_from_above() -> None:
    container = ContainerSpec.parse("0.45x0.32x0.20")
    cell = build_cell(container)
    heightmap = np.zeros(container.grid_shape, np.float32)
    heightmap[3:10, 2:5] = 0.08
    heightmap[20, 20] = 0.15
    add_heightfield(cell.spec, cell.spec.body("container"), heightmap, container)
    model = cell.spec.compile()
    data = mujoco.MjData(model)

    def ray_heights() -> np.ndarray:
        mujoco.mj_forward(model, data)
        T = cell.T_world_container
        found = np.zeros(container.grid_shape)
        geom = np.zeros(1, np.int32)
        for ix in range(container.nx):
            for iy in range(container.ny):
                start = T[:3, 3] + [(ix + 0.5) * container.cell_xy, (iy + 0.5) * container.cell_xy,
                                    0.5]
                found[ix, iy] = 0.5 - mujoco.mj_ray(model, data, start, np.array([0, 0, -1.0]),
                                                    None, 1, -1, geom)
        return found

    np.testing.assert_allclose(ray_heights(), heightmap, atol=1e-6)
    heightmap[30:40, 10:20] = 0.12  # a later scan replaces the surface of the compiled scene
    set_heightfield(model, heightmap, container)
    np.testing.assert_allclose(ray_heights(), heightmap, atol=1e-6)


def test_plan_json_holds_poses_suction_point_and_a_rehearsal(planned: Path) -> None:
    record = json.loads((planned / "plan.json").read_text())
    assert record["status"] == "planned"
    (step,) = record["steps"]
    assert step["object"] in BUFFER
    for key in ("pose_container", "pose_base"):
        assert set(step[key]) == {"translation", "rotation_xyzw"}
    assert len(step["suction_point_base"]) == 3
    rehearsal = step["rehearsal"]
    assert rehearsal["passed"] is True
    assert rehearsal["drift"] <= 0.005 and rehearsal["tilt_deg"] <= 3.0
    assert len(rehearsal["candidates"]) >= 1
    trajectory = step["trajectory"]
    assert trajectory["joint_names"] == [f"joint{i}" for i in range(1, 8)]
    assert [e["on"] for e in trajectory["suction"]] == [True, False]
    with np.load(planned / "scan.npz", allow_pickle=False) as scan:
        assert scan["heightmap"].shape == TOTE.grid_shape and scan["heightmap"].dtype == np.float32
        assert scan["observed"].dtype == bool and scan["observed"].mean() > 0.9
        assert (scan["predicted"] >= scan["heightmap"] - 1e-6).all()


def test_the_trajectory_in_plan_json_is_within_the_pandas_limits(planned: Path) -> None:
    """From plan.json alone: finite differences of the positions over time_from_start."""
    trajectory = json.loads((planned / "plan.json").read_text())["steps"][0]["trajectory"]
    t = np.array([p["time_from_start"] for p in trajectory["points"]])
    q = np.array([p["positions"] for p in trajectory["points"]])
    assert len(t) > 100 and t[0] == 0.0
    assert (np.diff(t) > 0).all(), "time_from_start must increase strictly"
    assert (q >= Q_MIN).all() and (q <= Q_MAX).all()
    v = np.diff(q, axis=0) / np.diff(t)[:, None]
    tv = (t[1:] + t[:-1]) / 2
    a = np.diff(v, axis=0) / np.diff(tv)[:, None]
    ta = (tv[1:] + tv[:-1]) / 2
    j = np.diff(a, axis=0) / np.diff(ta)[:, None]
    assert (np.abs(v) <= DQ_MAX).all(), np.abs(v).max(axis=0)
    assert (np.abs(a) <= DDQ_MAX).all(), np.abs(a).max(axis=0)
    assert (np.abs(j) <= DDDQ_MAX).all(), np.abs(j).max(axis=0)
    assert np.abs(v).max() > 0.2  # it does move
    on, off = (e["time_from_start"] for e in trajectory["suction"])
    assert 0 < on < off < t[-1]


def test_the_plan_executed_open_loop_places_the_object(cell_and_job, planned: Path,
                                                       tmp_path: Path) -> None:
    cell, job, _ = cell_and_job
    plan = read_plan(planned)
    name = plan.record["steps"][0]["object"]
    check = cell.execute(name, plan.trajectories[0], plan.T_container_objects[0])
    assert check.attached
    assert check.within(), check
    # The next frame shows the object where the plan predicted it.
    next_job = cell.write_job(tmp_path / "next", BUFFER, np.random.default_rng(4), SensorNoise())
    assert main(["rehearse", str(job), "--out", str(planned), "--after",
                 str(next_job.parent / "depth_0.png")]) == 0
    after = json.loads((planned / "after.json").read_text())
    assert after["drifted"] is False, after
    assert (planned / "after_diff.png").stat().st_size > 1000


def test_after_flags_a_step_whose_object_is_not_where_planned(cell_and_job, planned: Path,
                                                              tmp_path: Path) -> None:
    _, job, _ = cell_and_job
    # The "next frame" is the frame before the step: the planned object is missing.
    out = tmp_path / "out"
    shutil.copytree(planned, out)
    for name in ("after.json", "after_diff.png"):
        (out / name).unlink(missing_ok=True)
    assert main(["rehearse", str(job), "--out", str(out), "--after",
                 str(job.parent / "depth_0.png")]) == 0
    after = json.loads((out / "after.json").read_text())
    assert after["drifted"] is True and after["max_error"] > 0.02


@pytest.mark.parametrize(("edit", "field"), [
    (lambda d: d["camera"]["pose"].update(translation=[3.0, 0.0, 0.6]), "container.pose"),
    (lambda d: d.update(buffer=["no_such_object"]), "buffer.0"),
    (lambda d: d["container"].update(size=[0.45, 0.32, 0.06]), "buffer."),
    (lambda d: d["container"].update(pose={"matrix": [[1, 0, 0, 0.3], [0, 2, 0, -0.2],
                                                       [0, 0, 1, -0.1], [0, 0, 0, 1]]}),
     "container.pose"),
    (lambda d: d["pick"]["pose"].update(translation=[2.5, 2.5, 0.0]), "pick.pose"),
    (lambda d: d.update(method="sdf_poses"), "sdf_poses"),  # no re-grasp in the cell
    (lambda d: d.update(method="sdf_turns"), "sdf_turns"),
])
def test_bad_jobs_are_one_line_errors_and_leave_no_output(cell_and_job, tmp_path: Path,
                                                          capsys, edit, field: str) -> None:
    _, job, _ = cell_and_job
    copy = _job_copy(job, tmp_path)
    _edit(copy, edit)
    out = tmp_path / "out"
    assert main(["rehearse", str(copy), "--out", str(out)]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("sdfpack rehearse: error: ") and "\n" not in err
    assert field in err, err
    assert not out.exists()


@pytest.mark.parametrize(("frame", "expected"), [
    (lambda d: d[:240, :320], "camera_info says 480x640"),
    (lambda d: np.full_like(d, np.nan), "valid"),
    (lambda d: d * 1000.0, "millimetres"),
])
def test_bad_frames_are_one_line_errors(cell_and_job, tmp_path: Path, capsys, frame,
                                        expected: str) -> None:
    import imageio.v3 as iio

    _, job, _ = cell_and_job
    copy = _job_copy(job, tmp_path)
    depth = iio.imread(copy.parent / "depth_0.png").astype(np.float32) / 1000.0
    depth[depth == 0] = np.nan
    np.save(copy.parent / "depth_bad.npy", frame(depth).astype(np.float32))
    _edit(copy, lambda d: d.update(frames=["depth_bad.npy"]))
    assert main(["rehearse", str(copy), "--out", str(tmp_path / "out")]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("sdfpack rehearse: error: ") and "\n" not in err
    assert "depth_bad.npy" in err and expected in err, err
    assert not (tmp_path / "out").exists()


def test_sdf_yaws8_is_planned_at_its_eight_yaws(cell_and_job, tmp_path: Path) -> None:
    """The half turns reach the real-cell plan: the shapes carry 8 yaws, the plan one of them."""
    from planner.shapes import FULL_TURN_YAWS
    from realcell.job import load_job
    from realcell.rehearse import _shapes, job_container

    _, job, models = cell_and_job
    copy = _job_copy(job, tmp_path)
    _edit(copy, lambda d: d.update(method="sdf_yaws8"))
    loaded = load_job(copy)
    shapes = _shapes(loaded, models, job_container(loaded))
    assert [len(s.orientations) for s in shapes] == [len(FULL_TURN_YAWS)] * len(BUFFER)
    out = tmp_path / "out"
    assert main(["rehearse", str(copy), "--out", str(out), "--no-rehearse"]) == 0
    (step,) = read_plan(out).record["steps"]
    x, y, z, w = step["pose_container"]["rotation_xyzw"]
    assert abs(x) < 1e-6 and abs(y) < 1e-6  # upright
    yaw = 2.0 * np.arctan2(z, w) % (2.0 * np.pi)
    assert np.isclose(np.asarray(FULL_TURN_YAWS), yaw, atol=1e-6).any(), yaw


def test_an_existing_output_directory_is_not_overwritten(cell_and_job, planned: Path,
                                                         capsys) -> None:
    _, job, _ = cell_and_job
    before = (planned / "plan.json").read_text()
    assert main(["rehearse", str(job), "--out", str(planned)]) == 2
    assert "not empty" in capsys.readouterr().err
    assert (planned / "plan.json").read_text() == before


def test_without_rehearsal_the_plan_still_has_a_timed_trajectory(cell_and_job,
                                                                 tmp_path: Path) -> None:
    _, job, _ = cell_and_job
    out = tmp_path / "out"
    assert main(["rehearse", str(job), "--out", str(out), "--no-rehearse"]) == 0
    plan = read_plan(out)
    step = plan.record["steps"][0]
    assert step["rehearsal"]["drift"] is None
    assert plan.trajectories[0].duration > 3.0
    assert [e.on for e in plan.trajectories[0].suction] == [True, False]


@pytest.fixture(scope="module")
def service_client(cell_and_job):
    from fastapi.testclient import TestClient

    from realcell.job import load_job
    from sdfpack.serve import RehearsalService, make_app

    _, job, _ = cell_and_job
    service = RehearsalService(load_job(job))
    with TestClient(make_app(service)) as client:
        yield client, service


def _frame_body(job: Path) -> dict:
    import base64

    import imageio.v3 as iio

    pixels = iio.imread(job.parent / "depth_0.png").astype("<u2")
    return {"width": pixels.shape[1], "height": pixels.shape[0], "encoding": "16UC1",
            "data": base64.b64encode(pixels.tobytes()).decode()}


def test_the_service_plans_from_a_posted_frame(cell_and_job, service_client) -> None:
    _, job, _ = cell_and_job
    client, _ = service_client
    health = client.get("/health")
    assert health.status_code == 200 and health.json()["status"] == "ok"
    assert client.get("/openapi.json").json()["paths"].keys() >= {"/plan", "/health"}
    response = client.post("/plan", json={"frames": [_frame_body(job)],
                                          "buffer": ["juice_box", "tea_box"],
                                          "rehearse": False})
    assert response.status_code == 200, response.text
    plan = response.json()
    assert plan["status"] == "planned" and plan["buffer"] == ["juice_box", "tea_box"]
    assert plan["steps"][0]["object"] in ("juice_box", "tea_box")
    assert len(plan["steps"][0]["trajectory"]["points"]) > 100


@pytest.mark.parametrize(("change", "status", "expected"), [
    (lambda b: b["frames"][0].update(data="not base64!"), 422, "frames.0.data"),
    (lambda b: b["frames"][0].update(width=320), 422, "bytes for a 320x480"),
    (lambda b: b["frames"][0].update(path="/etc/passwd"), 422, "path"),
    (lambda b: b.update(buffer=["no_such_object"]), 422, "no_such_object"),
])
def test_the_service_rejects_bad_requests(cell_and_job, service_client, change, status: int,
                                          expected: str) -> None:
    _, job, _ = cell_and_job
    client, _ = service_client
    body = {"frames": [_frame_body(job)], "rehearse": False}
    change(body)
    response = client.post("/plan", json=body)
    assert response.status_code == status
    assert expected in response.text


def test_the_service_caps_request_bodies(service_client) -> None:
    from sdfpack.serve import MAX_BODY_BYTES

    client, _ = service_client
    response = client.post("/plan", content=b"{}", headers={
        "content-length": str(MAX_BODY_BYTES + 1), "content-type": "application/json"})
    assert response.status_code == 413


def test_the_service_binds_to_loopback_unless_told_otherwise() -> None:
    from rich.console import Console

    from realcell.errors import JobError
    from sdfpack.serve import check_host

    console = Console(record=True)
    check_host("127.0.0.1", False, console)
    check_host("::1", False, console)
    with pytest.raises(JobError, match="--allow-remote"):
        check_host("0.0.0.0", False, console)
    check_host("0.0.0.0", True, console)
    assert "warning" in console.export_text()


def test_sdfpack_serve_answers_on_loopback(cell_and_job) -> None:
    import socket
    import subprocess
    import sys
    import time
    import urllib.request

    _, job, _ = cell_and_job
    with socket.socket() as probe:
        probe.bind(("127.0.0.1", 0))
        port = probe.getsockname()[1]
    server = subprocess.Popen([sys.executable, "-m", "sdfpack.cli", "serve", str(job),
                               "--port", str(port)], stdout=subprocess.PIPE,
                              stderr=subprocess.STDOUT)
    try:
        deadline = time.monotonic() + 120
        while True:
            try:
                with urllib.request.urlopen(f"http://127.0.0.1:{port}/health", timeout=2) as r:
                    assert json.loads(r.read())["status"] == "ok"
                    break
            except OSError:
                assert server.poll() is None, server.stdout.read().decode()
                assert time.monotonic() < deadline, "the service did not come up"
                time.sleep(0.5)
        with urllib.request.urlopen(f"http://127.0.0.1:{port}/docs", timeout=5) as r:
            assert b"swagger" in r.read().lower()
    finally:
        server.terminate()
        server.wait(timeout=30)


def test_the_plan_starts_and_ends_where_the_job_says_the_arm_is(cell_and_job,
                                                               tmp_path: Path) -> None:
    _, job, _ = cell_and_job
    copy = _job_copy(job, tmp_path)
    start = [1.2, -0.3, 0.1, -2.2, 0.0, 1.9, 0.8]
    _edit(copy, lambda d: d.update(robot={"start": start}))
    assert main(["rehearse", str(copy), "--out", str(tmp_path / "out"), "--no-rehearse"]) == 0
    trajectory = read_plan(tmp_path / "out").trajectories[0]
    np.testing.assert_allclose(trajectory.positions[0], start, atol=1e-9)
    np.testing.assert_allclose(trajectory.positions[-1], start, atol=1e-6)
    _edit(copy, lambda d: d.update(robot={"start": [0, 0, 0, 0.5, 0, 0, 0]}))
    assert main(["rehearse", str(copy), "--out", str(tmp_path / "out2")]) == 2


def test_the_rehearse_directory_is_a_run_directory_record_renders(planned: Path,
                                                                  tmp_path: Path) -> None:
    """``sdfpack record`` rebuilds the scan scene (height field, pick support, the real
    container pose) from run.json and renders the rehearsed motion."""
    import imageio.v3 as iio

    from twin.runlog import read_run

    run = read_run(planned)
    assert run.run["kind"] == "rehearsal" and run.run["mode"] == "robot"
    arrays = run.step_arrays(0)
    assert arrays["cloud"].shape[1] == 3 and len(arrays["cloud"]) > 10_000
    assert arrays["trajectory_qpos"].shape[0] == arrays["trajectory_time"].shape[0] > 100
    still = tmp_path / "still.png"
    assert main(["record", str(planned), "--still", str(still), "--step", "0",
                 "--size", "320x180"]) == 0
    image = iio.imread(still)
    assert image.shape[:2] == (180, 320) and image.std() > 10
    video = tmp_path / "rehearsal.mp4"
    assert main(["record", str(planned), "-o", str(video), "--size", "320x180", "--fps", "5",
                 "--speed", "8", "--no-cards"]) == 0
    assert video.stat().st_size > 10_000


def test_the_viewer_poses_the_arm_in_a_rehearsal_run(planned: Path) -> None:
    import viser

    from twin.runlog import read_run
    from web.robot import RobotView

    run = read_run(planned)
    server = viser.ViserServer(host="127.0.0.1", port=0, verbose=False)
    try:
        view = RobotView(server.scene, server.gui, run)
        T_container_world = view._T_cw
        np.testing.assert_allclose(np.linalg.inv(T_container_world),
                                   np.asarray(run.run["T_world_container"]), atol=1e-9)
    finally:
        server.stop()


def test_the_browser_shows_a_rehearsal_with_its_real_point_cloud(planned: Path,
                                                                 tmp_path: Path) -> None:
    """``sdfpack view`` on a rehearse directory in real Chromium: the scan, the planned
    object, the robot, and the real camera's points, which the canvas shows (it changes
    when they are hidden)."""
    import io
    import sys
    import time

    from PIL import Image

    sys.path.insert(0, str(Path(__file__).parent))
    from browser import open_page

    from web.app import ReplayApp

    app = ReplayApp(planned, port=0, shadows=False)
    try:
        app.start()
        app.select_step(0)
        cloud = app.scene._real_cloud
        assert cloud is not None and len(cloud.points) > 10_000
        def shot() -> np.ndarray:
            return np.asarray(Image.open(io.BytesIO(page.screenshot(timeout=60_000)))
                              .convert("RGB"), dtype=np.int16)

        def still(timeout: float = 60.0) -> np.ndarray:
            """A screenshot once three in a row, 0.5 s apart, agree (all has arrived)."""
            last, same, end = shot(), 1, time.monotonic() + timeout
            while same < 3 and time.monotonic() < end:
                time.sleep(0.5)
                now = shot()
                same, last = (same + 1 if np.array_equal(now, last) else 1), now
            return last

        def changed_share(a: np.ndarray, b: np.ndarray) -> float:
            return float((np.abs(a - b).max(axis=2) > 24).mean())

        with open_page(app.url) as page:
            time.sleep(4.0)  # meshes and points arrive, the first frames render
            shown = still()
            with app.server.atomic():
                app.scene.show_cloud(None)
            end, share = time.monotonic() + 60.0, 0.0
            while share <= 0.01 and time.monotonic() < end:  # the points go
                time.sleep(0.5)
                share = changed_share(shown, shot())
        assert shown.std() > 10, "the canvas looks empty"
        assert share > 0.01, share
    finally:
        app.stop()
