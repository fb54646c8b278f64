"""The JSON schema of a run directory's ``run.json`` and ``metrics.json`` (pydantic, strict).

Types are JSON's own (``strict``: no "3" for 3, no 1 for true), numbers finite and within
plausible ranges, required fields present. Fields a writer may add later are allowed and kept
(``extra="allow"``), as are the fields of records whose schema belongs to another module: the
camera (:meth:`twin.cell.CameraSpec.from_record`), a rehearsal's scene
(:func:`twin.scan_scene.scan_scene_cell`) and an execution's details.
"""

from __future__ import annotations

from typing import Annotated, Any, ClassVar, Literal

from pydantic import BaseModel, ConfigDict, Field, model_validator

from planner.container import ContainerSpec

MAX_VOXELS = 10**8
"""Largest container grid (nx * ny * nz) a run may record; the paper's is 153,600."""

_BIG = 10**9
Finite = Annotated[float, Field(allow_inf_nan=False, ge=-1e9, le=1e9)]
NonNegative = Annotated[float, Field(allow_inf_nan=False, ge=0.0, le=1e9)]
Fraction = Annotated[float, Field(allow_inf_nan=False, ge=0.0, le=1.0)]
Count = Annotated[int, Field(ge=0, le=_BIG)]
Name = Annotated[str, Field(min_length=1, max_length=512)]
Side = Annotated[float, Field(allow_inf_nan=False, gt=0.0, le=10.0)]  # [m]
Vector3 = Annotated[list[Finite], Field(min_length=3, max_length=3)]
Quaternion = Annotated[list[Finite], Field(min_length=4, max_length=4)]


class Record(BaseModel):
    """A JSON object: strict JSON types; fields beyond the schema are allowed and kept.

    An optional field may be left out; only the fields in ``nullable`` may also be ``null``
    (readers take a missing field's default, so a ``null`` elsewhere would reach them).
    """

    model_config = ConfigDict(strict=True, extra="allow")
    nullable: ClassVar[frozenset[str]] = frozenset()

    @model_validator(mode="before")
    @classmethod
    def _no_null(cls, data: Any) -> Any:
        if isinstance(data, dict):
            for name, value in data.items():
                if value is None and name in cls.model_fields and name not in cls.nullable:
                    raise ValueError(f"'{name}' must not be null")
        return data


class ContainerRecord(Record):
    """``run.json["container"]``: :class:`planner.container.ContainerSpec`'s fields."""

    model_config = ConfigDict(strict=True, extra="forbid")

    width: Side
    depth: Side
    height: Side
    cell_xy: Side
    cell_z: Side

    @model_validator(mode="after")
    def _grid(self) -> ContainerRecord:
        spec = ContainerSpec(**self.model_dump())  # InvalidInputError is a ValueError
        if spec.nx * spec.ny * spec.nz > MAX_VOXELS:
            raise ValueError(f"grid {spec.voxel_shape} has more than {MAX_VOXELS} voxels")
        return self


class ConfigRecord(Record):
    """``run.json["config"]``: the planner's settings."""

    nullable = frozenset({"max_objects", "length"})

    method: Name
    order: Name
    buffer_size: Annotated[int, Field(ge=1, le=1000)]
    weights: dict[str, Finite] | None = None
    truncation: Annotated[float, Field(allow_inf_nan=False, gt=0.0, le=1e3)] | None = None
    max_objects: Annotated[int, Field(ge=1, le=_BIG)] | None = None
    length: Annotated[int, Field(ge=1, le=_BIG)] | None = None


class ObjectRecord(Record):
    """``run.json["objects"][name]``: what the planner knew of an object."""

    volume: NonNegative = 0.0
    extents: Annotated[list[NonNegative], Field(min_length=3, max_length=3)] | None = None
    yaws: list[Finite] | None = None
    mass: NonNegative | None = None
    color_rgb: Annotated[list[Fraction], Field(min_length=3, max_length=3)] | None = None


class BodyRecord(Record):
    """``run.json["bodies"][body]``: the object a MuJoCo body holds and its qpos address."""

    object: Name
    qposadr: Annotated[int, Field(ge=0, le=10**6)]


class PlacementRecord(Record):
    """A placement (:meth:`planner.placement.Placement.to_dict`)."""

    buffer_index: Count
    object_name: Name
    yaw_index: Count
    yaw: Finite
    ix: Count
    iy: Count
    z: Finite
    cost: Finite
    position: Vector3
    quaternion: Quaternion


class MapRecord(Record):
    """A score map's record (:meth:`planner.packer.Proposal.map_records`)."""

    key: Name
    object: Name
    yaw: Finite
    terms: list[Name]


class ExecutionRecord(Record):
    """What the twin did with a placement (the fields the replays read)."""

    nullable = frozenset({"body"})

    body: Name | None = None
    position_drift: NonNegative | None = None
    tilt: NonNegative | None = None
    in_container: bool | None = None


class EpisodeRecord(Record):
    """The episode's state after a step (:meth:`planner.episode.EpisodeState.to_dict`)."""

    steps: Count | None = None
    consumed: Count | None = None
    buffer: list[str] | None = None
    packed: list[str] | None = None
    failed: list[str] | None = None
    lost: list[str] | None = None
    plan_times: list[NonNegative] | None = None


class StepRecord(Record):
    """``run.json["steps"][i]``."""

    nullable = frozenset({"placement", "planned", "execution"})

    index: Count
    buffer: list[str] | None = None
    placement: PlacementRecord | None = None
    planned: PlacementRecord | None = None
    candidates: list[PlacementRecord] | None = None
    success: bool | None = None
    failed_objects: list[str] | None = None
    timings: dict[str, Finite] | None = None
    maps: list[MapRecord] | None = None
    execution: ExecutionRecord | None = None
    episode: EpisodeRecord | None = None


class SwitchRecord(Record):
    """``run.json["rehearsal"]`` and ``["nudge"]``: settings with an on/off switch."""

    enabled: bool | None = None
    scan_margin: NonNegative | None = None


class RunRecord(Record):
    """``run.json`` after its ``format`` and ``version`` were checked."""

    format: Literal["sdfpack-run"]
    version: Literal[1]
    status: Literal["running", "finished"]
    mode: Literal["geometric", "physics", "robot"]
    kind: Name | None = None
    objects_spec: str | None = None
    seed: Annotated[int, Field(ge=0, le=2**63 - 1)] | None = None
    container: ContainerRecord
    config: ConfigRecord
    versions: dict[str, str] | None = None
    sequence: list[Name]
    objects: dict[str, ObjectRecord]
    steps: list[StepRecord]
    bodies: dict[str, BodyRecord] | None = None
    camera: dict[str, Any] | None = None
    scene: dict[str, Any] | None = None
    rehearsal: SwitchRecord | None = None
    nudge: SwitchRecord | None = None
    clearance: Annotated[float, Field(allow_inf_nan=False, ge=0.0, le=0.1)] | None = None
    T_world_container: Annotated[list[Annotated[list[Finite], Field(
        min_length=4, max_length=4)]], Field(min_length=4, max_length=4)] | None = None

    @model_validator(mode="after")
    def _consistent(self) -> RunRecord:
        for position, step in enumerate(self.steps):
            if step.index != position:
                raise ValueError(f"steps.{position}.index is {step.index}, expected {position}")
        unknown = sorted(set(self.sequence) - set(self.objects))
        if unknown:
            raise ValueError(f"'sequence' names objects missing from 'objects': "
                             f"{', '.join(unknown[:5])}")
        return self


class MetricsRecord(Record):
    """``metrics.json``: the episode's metrics so far (all optional; others kept)."""

    packed_volume: NonNegative | None = None
    compactness: NonNegative | None = None
    pyramidality: NonNegative | None = None
    count: Count | None = None
    failed: Count | None = None
    steps: Count | None = None
    success_rate: Fraction | None = None
    max_height: NonNegative | None = None
    time_per_object: NonNegative | None = None
    time_median: NonNegative | None = None
    time_p95: NonNegative | None = None
    drift_median: NonNegative | None = None
    drift_max: NonNegative | None = None
    tilt_max_deg: NonNegative | None = None
    realised_fraction: Fraction | None = None
    left_container: Count | None = None
    arm_wall_contacts: Count | None = None
    wall_time: NonNegative | None = None
    status: str | None = None
    timings: dict[str, Finite] | None = None
