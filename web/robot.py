"""The Panda and its suction tool in the replay, posed from a robot-mode run's trajectory.

The arm-only cell (``twin.cell.build_cell``) is compiled once; every visual geom of the arm
and tool (group 2) becomes one viser mesh node, uploaded once. A step change or a frame of
the step's trajectory chunk only sends poses: the arm joints are the first 7 entries of the
run's qpos (the robot is attached first in the run's model), forward kinematics gives every
geom's world pose, expressed in the container frame (the viewer's world frame).
"""

from __future__ import annotations

from collections.abc import Callable
from functools import cache

import mujoco
import numpy as np
import viser

from planner.container import ContainerSpec
from planner.errors import InvalidInputError
from twin.cell import ARM_JOINTS, HOME_QPOS, CameraSpec, CellLayout, build_cell
from twin.runlog import RunData, RunDirError

ARM_DOF = 7
VISUAL_GROUP = 2
TRAJECTORY_KEYS = ("trajectory_time", "trajectory_qpos")


def has_trajectory(run: RunData) -> bool:
    """Whether the run stores robot trajectories (``robot`` mode)."""
    return run.run.get("mode") == "robot" or (run.path / "trajectory.npz").is_file()


def frame_robot_camera(server: viser.ViserServer, size: tuple[float, float, float]) -> None:
    """Initial camera framing the container and the arm (which stands at -x of it)."""
    w, d, h = size
    server.initial_camera.position = (w + 0.3, -d - 0.5, h + 0.45)
    server.initial_camera.look_at = (-0.1, d / 2, h / 3)


def _dedup(vertices: np.ndarray, faces: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Merges repeated vertices (MuJoCo meshes repeat them per face), halving uploads."""
    unique, inverse = np.unique(vertices, axis=0, return_inverse=True)
    return unique.astype(np.float32), inverse.reshape(-1)[faces].astype(np.uint32)


def _geom_mesh(model: mujoco.MjModel, g: int) -> tuple[np.ndarray, np.ndarray] | None:
    """Vertices and faces of visual geom ``g`` in its own frame (None: type not drawn)."""
    kind = model.geom_type[g]
    size = model.geom_size[g]
    if kind == mujoco.mjtGeom.mjGEOM_MESH:
        m = model.geom_dataid[g]
        v0, f0 = model.mesh_vertadr[m], model.mesh_faceadr[m]
        vertices = model.mesh_vert[v0: v0 + model.mesh_vertnum[m]]
        faces = model.mesh_face[f0: f0 + model.mesh_facenum[m]]
        return _dedup(vertices, faces)
    import trimesh

    if kind == mujoco.mjtGeom.mjGEOM_CYLINDER:
        mesh = trimesh.creation.cylinder(radius=size[0], height=2 * size[1], sections=32)
    elif kind == mujoco.mjtGeom.mjGEOM_CAPSULE:
        mesh = trimesh.creation.capsule(radius=size[0], height=2 * size[1])
    elif kind == mujoco.mjtGeom.mjGEOM_SPHERE:
        mesh = trimesh.creation.icosphere(radius=size[0])
    elif kind == mujoco.mjtGeom.mjGEOM_BOX:
        mesh = trimesh.creation.box(extents=2 * size[:3])
    else:
        return None
    return mesh.vertices.astype(np.float32), mesh.faces.astype(np.uint32)


def _geom_rgb(model: mujoco.MjModel, g: int) -> tuple[int, int, int]:
    mat = model.geom_matid[g]
    rgba = model.mat_rgba[mat] if mat >= 0 else model.geom_rgba[g]
    return tuple(round(255 * float(c)) for c in rgba[:3])  # type: ignore[return-value]


@cache
def _arm_model(container: tuple[tuple[str, float], ...], camera: CameraSpec,
               layout: CellLayout | None = None) -> tuple[mujoco.MjModel, np.ndarray]:
    """The compiled arm-only cell and ``T_container_world``, per container record, the
    run's cameras and its layout (a rehearsal's real container pose; default the twin's)."""
    cell = build_cell(ContainerSpec(**dict(container)), layout, camera)
    model = cell.spec.compile()
    adr = [int(model.joint(j).qposadr[0]) for j in ARM_JOINTS]
    assert adr == list(range(ARM_DOF)), f"arm joints are not qpos[0:7]: {adr}"
    return model, np.linalg.inv(cell.T_world_container)


def _layout(run: RunData) -> CellLayout | None:
    """The layout a rehearsal run was simulated in (``run.json["scene"]["layout"]``)."""
    record = (run.run.get("scene") or {}).get("layout")
    if not isinstance(record, dict):
        return None
    return CellLayout.from_record(record)


class RobotView:
    """Mesh nodes of the arm and tool, posed per step (and trajectory frame)."""

    def __init__(self, scene: viser.SceneApi, gui: viser.GuiApi, run: RunData,
                 prefix: str = "/run", on_change: Callable[[], None] | None = None) -> None:
        """Compiles the arm model and adds one mesh node per visual geom (hidden until posed).

        Raises:
            RunDirError: the run's qpos layout does not start with the 7 arm joints.
        """
        self.run = run
        bodies = run.run.get("bodies") or {}
        first = min((int(b["qposadr"]) for b in bodies.values()), default=ARM_DOF)
        if first < ARM_DOF:
            raise RunDirError(f"run '{run.path}': object qpos starts at {first}, inside the arm")
        items = tuple(sorted((k, float(v)) for k, v in run.run["container"].items()))
        try:
            camera = CameraSpec.from_record(run.run.get("camera"))
            self.model, self._T_cw = _arm_model(items, camera, _layout(run))
        except InvalidInputError as exc:
            raise RunDirError(f"run '{run.path}': {exc}") from None
        self.data = mujoco.MjData(self.model)
        self.geoms: list[int] = []
        self.nodes: dict[str, viser.MeshHandle] = {}
        for g in range(self.model.ngeom):
            body = self.model.body(self.model.geom_bodyid[g]).name
            if self.model.geom_group[g] != VISUAL_GROUP or not body.startswith("panda/"):
                continue
            mesh = _geom_mesh(self.model, g)
            if mesh is None:
                continue
            name = self.model.geom(g).name or f"geom{g}"
            self.nodes[name] = scene.add_mesh_simple(
                f"{prefix}/robot/{name.replace('/', '_')}", mesh[0], mesh[1],
                color=_geom_rgb(self.model, g), visible=False, cast_shadow=False,
                receive_shadow=False)
            self.geoms.append(g)
        self._chunks: dict[int, tuple[np.ndarray, np.ndarray]] = {}
        self.index, self.frame, self._syncing = -1, 0, False
        self._on_change = on_change or (lambda: None)
        with gui.add_folder("Robot"):
            self.checkbox = gui.add_checkbox("Robot", True)
            self.slider = gui.add_slider("frame", min=0, max=1, step=1, initial_value=0)
            self.info = gui.add_markdown("")
        self.checkbox.on_update(lambda _: self._apply())
        self.slider.on_update(lambda _: self._on_slider())

    def sync(self, run: RunData) -> None:
        """Takes a re-read run (a run still being written): forgets steps read as empty."""
        self.run = run
        self._chunks = {k: v for k, v in self._chunks.items() if len(v[1])}

    def _load(self, index: int) -> tuple[np.ndarray, np.ndarray]:
        """Times and arm qpos of step ``index``'s chunk; empty for no chunk or a step file
        that does not load (the viewer's status line reports that one)."""
        if index not in self._chunks:
            t, q = np.zeros(0), np.zeros((0, ARM_DOF))
            try:
                data = self.run.step_arrays(index, keys=TRAJECTORY_KEYS) if index >= 0 else {}
            except RunDirError:
                return t, q  # not cached: a run still being written may complete it
            if "trajectory_qpos" in data and data["trajectory_qpos"].shape[1] >= ARM_DOF:
                t, q = data["trajectory_time"], data["trajectory_qpos"][:, :ARM_DOF]
            self._chunks[index] = (t, q)
        return self._chunks[index]

    def chunk(self, index: int) -> np.ndarray:
        """Arm qpos ``[T, 7]`` of step ``index``'s trajectory chunk (read once, cached)."""
        return self._load(index)[1]

    def _qpos(self, index: int, frame: int) -> np.ndarray:
        """Arm qpos at ``frame`` of step ``index``; an empty chunk takes an earlier step's
        last frame, else the home pose."""
        q = self.chunk(index)
        if len(q):
            return q[int(np.clip(frame, 0, len(q) - 1))]
        for earlier in range(index - 1, -1, -1):
            if len(self.chunk(earlier)):
                return self.chunk(earlier)[-1]
        return np.asarray(HOME_QPOS)

    def show_step(self, index: int) -> None:
        """Poses the robot at the last trajectory frame of step ``index`` (the scan pose)."""
        self.index = index
        n = len(self.chunk(index))
        self.frame = max(n - 1, 0)
        self._syncing = True
        try:
            self.slider.max = max(n - 1, 1)
            self.slider.disabled = n < 2
            self.slider.value = self.frame
        finally:
            self._syncing = False
        self._apply()

    def show_frame(self, frame: int) -> None:
        """Poses the robot at ``frame`` of the selected step's chunk."""
        self.frame = int(frame)
        if self.slider.value != self.frame:
            self._syncing = True
            try:
                self.slider.value = self.frame
            finally:
                self._syncing = False
        self._apply()

    def _on_slider(self) -> None:
        if not self._syncing:
            self.frame = int(self.slider.value)
            self._on_change()

    def pose(self, geom: int) -> tuple[np.ndarray, np.ndarray]:
        """Position and wxyz of visual geom ``geom`` in the container frame (current pose)."""
        R = self._T_cw[:3, :3] @ self.data.geom_xmat[geom].reshape(3, 3)
        p = self._T_cw[:3, :3] @ self.data.geom_xpos[geom] + self._T_cw[:3, 3]
        wxyz = np.zeros(4)
        mujoco.mju_mat2Quat(wxyz, R.reshape(-1))
        return p, wxyz

    def _apply(self) -> None:
        visible = bool(self.checkbox.value)
        self.data.qpos[:ARM_DOF] = self._qpos(self.index, self.frame)
        mujoco.mj_kinematics(self.model, self.data)
        for g, node in zip(self.geoms, self.nodes.values(), strict=True):
            if visible:
                node.position, node.wxyz = self.pose(g)
            if node.visible != visible:
                node.visible = visible
        times, q = self._load(self.index)
        n = len(q)
        t = f", t = {times[min(self.frame, len(times) - 1)]:.2f} s" if len(times) else ""
        self.info.content = f"step {self.index}: frame {self.frame} / {max(n - 1, 0)}{t}"
