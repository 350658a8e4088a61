"""Exact speed-ups of the VMAS physics step, applied to the worlds this package creates.

VMAS 1.5.2's ``World.step`` computes a friction force for every entity in every substep,
fixed walls and goal markers included. An entity that can neither move nor rotate never reads
its force or torque (``_integrate_state`` integrates movable and rotatable entities only, and
collision forces are added to a fixed entity's entries never), so that work changes nothing.
VMAS computes friction only in worlds (or for entities) that have some; of the built-in
scenarios that is VMAS's give_way (world friction 0.1; 2 robots, 10 fixed entities, 5 substeps),
where the skipped work is about a quarter of a step. The others compute none for their fixed
entities, and their step is unchanged (benchmarks/bench_physics.py, docs/performance.md).

``skip_fixed_entity_friction`` overrides the friction method on one world instance, not on the
VMAS class, so other users of VMAS in the same process see the simulator unchanged. Trajectories
are bit for bit those of the unmodified simulator (tests/test_physics.py checks every built-in
scenario against it).
"""

from __future__ import annotations

from typing import Any


def skip_fixed_entity_friction(world: Any) -> None:
    """Make ``world`` skip the friction of entities that are neither movable nor rotatable (a
    simulator without the method is left as it is). The flags are read at every call, so an
    entity made movable during an episode gets its friction again from that substep on.
    """
    friction = getattr(world, "_apply_friction_force", None)
    if friction is None:
        return

    def friction_of_moving_entities(entity: Any) -> None:
        if entity.movable or entity.rotatable:
            friction(entity)

    # An attribute of the instance is found before the class's method, so World.step calls this.
    world._apply_friction_force = friction_of_moving_entities
