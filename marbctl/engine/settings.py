"""The settings of one evolutionary run: every parameter and every reading of docs/spec.md.

One pydantic model holds everything a run depends on besides its seed, so a run is a pure function
of ``(Settings, seed)``. The defaults are docs/spec.md's (or docs/model.md's, where a study
changed one); each alternative reading of a passage where the paper is silent or garbled
(docs/spec.md §10) is a ``Literal`` field, so an experiment file can vary it like any other factor.
"""

from __future__ import annotations

from typing import Literal

from pydantic import BaseModel, ConfigDict, Field, model_validator

Task = Literal["collision_avoidance", "gate_passing"]
Recombination = Literal["trivial", "cross"]


class Settings(BaseModel):
    """Everything one run depends on besides its seed (units: mm, degrees, cycles)."""

    model_config = ConfigDict(extra="forbid", frozen=True)

    # The paper's factors (Table 2).
    memory_genome: bool = Field(True, description="Use the per-robot Memory Genome (§7).")
    task: Task = Field("collision_avoidance", description="Fitness function (§4).")
    recombination: Recombination = Field(
        "trivial", description="Reproduction operator: clone the best, or Cross (§6)."
    )
    parents: int = Field(5, ge=1, le=64, description="Parent group size p; 1 = no reproduction.")

    # General settings (§8).
    robots: int = Field(26, ge=1, le=200, description="Swarm size.")
    cycles: int = Field(80_000, ge=1, description="Simulation cycles per run.")
    field: str = Field(
        "auto",
        description=(
            "World: 'auto' (empty for Collision Avoidance, gate for Gate Passing), 'empty', "
            "'gate', 'complex', or the path of a field file (TOML)."
        ),
    )
    t_snap: int = Field(50, ge=1, description="Cycles between fitness snapshots.")
    t_evap: int = Field(300, ge=1, description="Cycles between fitness evaporations.")
    evaporation: float = Field(2.0, gt=1.0, description="Evaporation divisor E.")
    mutation_interval: int = Field(100, ge=1, description="Cycles between mutations.")
    reproduction_interval: int = Field(200, ge=1, description="Cycles between reproductions.")
    memory_interval: int = Field(1000, ge=1, description="Cycles between Memory Genome restores.")
    record_interval: int = Field(
        1000, ge=1, description="Cycles between recorded population snapshots."
    )

    # Sensing.
    sensor_formula: Literal["product", "printed"] = Field(
        "product", description="d(x) with x·a·b (product) or the printed x − a·b (§3)."
    )
    sensor_mode: Literal["cone", "rays"] = Field(
        "cone",
        description="Exact cones, or a fan of rays per sensor (the pymunk reference's geometry).",
    )
    sensor_rays: int = Field(
        9, ge=2, le=64, description="Rays per sensor cone in 'rays' mode, edges included."
    )
    body: Literal["disc"] = Field("disc", description="Robot body for collision and sensing.")
    body_radius: float = Field(
        13.0,
        ge=5.0,
        le=30.0,
        description=(
            "Radius of the disc body, mm: 13 inscribes the Jasmine's 26 x 26 mm square, 18.38 "
            "circumscribes it (a square body's collisions lie between the two)."
        ),
    )
    robot_sensing: Literal["body", "centre"] = Field(
        "body",
        description=(
            "A cone sees another robot wherever part of its disc lies in the cone (body), or "
            "only if its centre does (centre; exact cones only)."
        ),
    )

    # Readings of the paper's open passages (docs/spec.md §10).
    action_restart: Literal["on_change", "every_step"] = Field(
        "on_change", description="Start λ(q) only when the state changes, or at every step."
    )
    collision_count: Literal["blocked_cycle", "contact", "snapshot"] = Field(
        "blocked_cycle",
        description=(
            "What counts as one collision: every blocked cycle, the start of a contact, or at "
            "most one per snapshot."
        ),
    )
    move_credit: Literal["tried", "moved"] = Field(
        "tried",
        description="Snapshot credit for a Move that tried to move, or only one that moved.",
    )
    contact: Literal["block", "slide"] = Field(
        "block", description="A blocked step stays put, or slides along the obstacle."
    )
    fitness_arithmetic: Literal["int", "float"] = Field(
        "int", description="Integer fitness with truncating evaporation, or real-valued."
    )
    tie: Literal["self", "lowest_index"] = Field(
        "self", description="Trivial reproduction ties: keep one's own genome, or lowest index."
    )
    move_op: Literal["action", "state"] = Field(
        "action", description="'op' of Algorithm 3.1: the running action, or the state's command."
    )
    children: Literal["one_per_robot"] = Field(
        "one_per_robot", description="Each robot receives one child from its own group."
    )
    memory_restore: Literal["after_reproduction", "before_reproduction"] = Field(
        "after_reproduction", description="Order of the Memory Genome restore and reproduction."
    )
    snapshot_phase: Literal["global", "per_robot"] = Field(
        "global",
        description=(
            "Fitness snapshots of all robots on the same cycles, or each robot on its own phase "
            '("for every robot separately", §3), spread evenly over t_snap.'
        ),
    )
    fresh_operands: Literal["uniform", "balanced"] = Field(
        "balanced",
        description=(
            "Operands of a comparison M9 makes from true/false: sensor–sensor, sensor–number, "
            "number–sensor with 1/3 each (balanced; the paper's examples compare sensors with "
            "sensors and with numbers), or a uniform pair of B+ ∪ H with at least one sensor "
            "(1.35 % sensor–sensor). The default since the reproduction study (docs/model.md)."
        ),
    )

    # A robot's fitness value when its genome is replaced, and the Memory Genome's reading.
    reproduction_fitness: Literal["keep", "inherit", "inherit_phased"] = Field(
        "inherit_phased",
        description=(
            "Fitness of a robot after reproduction: its own value (keep), or the value of the "
            "parent whose genome it cloned or whose topology Cross took (inherit), as the study "
            "of the fitness at a genome change chose (docs/model.md). inherit_phased, the "
            "default since the study of it under mating by encounter: the parent's value "
            "evaporated once more where the robot has evaporated since the parent last did, so "
            "that under mating = encounter, where every robot evaporates on its own phase, no "
            "value escapes an evaporation by passing to a robot that just evaporated; under the "
            "clock it is inherit."
        ),
    )
    restore_fitness: Literal["keep", "stored"] = Field(
        "keep",
        description=(
            "Fitness of a robot after a Memory Genome restore: its own value (keep), or the "
            "value stored with the genome (stored)."
        ),
    )
    memory_store: Literal["snapshot", "interval"] = Field(
        "snapshot",
        description=(
            "When the Memory Genome stores a better genome: after every fitness snapshot, or "
            "only every memory_interval cycles, just before the restore."
        ),
    )
    memory_decay: Literal["none", "evaporate"] = Field(
        "none",
        description=(
            "The stored fitness keeps its value (none), or evaporates with the robot's fitness "
            "every t_evap cycles (evaporate)."
        ),
    )
    memory_value: Literal["fitness", "earned"] = Field(
        "earned",
        description=(
            "The value the Memory Genome stores and compares: the robot's fitness (fitness), or "
            "the part of it the robot earned itself, without what it inherited in reproduction, "
            "evaporated like the fitness (earned). The default since the study of the Memory "
            "Genome's value (docs/model.md)."
        ),
    )
    final_events: Literal["apply", "skip"] = Field(
        "apply",
        description=(
            "The last cycle's reproduction, restore and mutation happen (apply), or the final "
            "population is the one after the last snapshot and evaporation (skip)."
        ),
    )

    # Reproduction with or without the swarm-wide clock (docs/model.md, "Mating by encounter").
    mating: Literal["clock", "encounter"] = Field(
        "clock",
        description=(
            "All robots reproduce together every reproduction_interval cycles with their p − 1 "
            "nearest robots (clock, the paper's), or each robot mates when another is within "
            "mating_range and mating_interval cycles have passed since its last mating, every "
            "timer of a robot on its own phase drawn from the seed (encounter)."
        ),
    )
    mating_range: float = Field(
        125.0,
        gt=0.0,
        description=(
            "Under encounter: the centre-to-centre distance in mm within which robots mate; "
            "125 mm is where sensors 2-7 stop seeing a robot (112 mm to its body, plus its "
            "13 mm radius)."
        ),
    )
    mating_interval: int = Field(
        200,
        ge=1,
        description="Under encounter: a robot's refractory cycles after it mated.",
    )

    # Initial placement (docs/spec.md §3; the starting density is a candidate of §10).
    start_clearance: float = Field(
        0.0,
        ge=0.0,
        description=(
            "Free space in mm each robot keeps at the start to every wall and every other robot, "
            "beyond touching."
        ),
    )
    start_region: float = Field(
        1.0,
        gt=0.0,
        le=1.0,
        description=(
            "Robots start in the centred rectangle of this fraction of the field's width and "
            "height (density × 1/start_region²)."
        ),
    )

    @model_validator(mode="after")
    def _check_combinations(self) -> Settings:
        if self.robot_sensing == "centre" and self.sensor_mode == "rays":
            raise ValueError(
                "robot_sensing 'centre' needs sensor_mode 'cone': a ray hits a robot's disc "
                "wherever it lies"
            )
        if self.mating == "encounter" and self.snapshot_phase == "per_robot":
            raise ValueError(
                "snapshot_phase 'per_robot' is a reading of the clock: under mating 'encounter' "
                "every robot's snapshots already keep a phase of its own"
            )
        return self

    def snapshot_offsets(self, robots: int) -> list[int]:
        """Each of ``robots`` robots' snapshot phase in cycles: robot i's snapshots follow the
        cycles t with (t - offset_i) mod t_snap = 0. All 0 for ``global``; ``per_robot`` spreads
        them evenly, offset_i = floor(i * t_snap / robots), so no random draw is spent and a
        replay of the same swarm has the same phases."""
        if self.snapshot_phase == "global":
            return [0] * robots
        return [i * self.t_snap // robots for i in range(robots)]

    @property
    def field_name(self) -> str:
        """The field actually used: 'auto' resolved by the task."""
        if self.field != "auto":
            return self.field
        return "gate" if self.task == "gate_passing" else "empty"
