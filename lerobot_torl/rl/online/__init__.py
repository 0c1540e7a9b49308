"""The online loop (paper App. A.4.3): the ``ChunkEnv`` / ``ReferenceSide`` protocol, the runner (warmup, then
collection with a concurrent learner), its episode log and learning curves, the two-process actor/learner mode,
one side per world (``sim``: the MuJoCo twin, ``robot``: the Piper + Pika rig, ``toy``: a numpy press task for
tests), and the ``torl-online`` CLI."""
