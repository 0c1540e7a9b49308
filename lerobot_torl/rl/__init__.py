"""Stage II of TORL-VLA (paper §3.3, App. A.4): refine the frozen Stage I reference online, one stage at a time.

* ``config`` — the Stage II settings (the paper's Table 5 numbers) that every part below reads;
* ``reference`` — the frozen reference as Stage II queries it (one ``ReferenceQuery`` per chunk);
* ``refiner/`` — what is learned: the actor context, chunk labels, chunk replay, networks, losses, learner;
* ``stage/`` — which refiner acts: the stage estimator, the route gate, estimator-routed querying, its samples;
* ``online/`` — the loop that collects and learns: the chunk-env protocol, the runner, its episode log, the
  two-process actor/learner, and one side per world (``sim``, ``robot``, ``toy``), and ``torl-online``.

The deployable combined policy built from these parts is ``lerobot_torl.policies.torl``; the diagnostics of a
trained refiner are in ``lerobot_torl.eval``. Docs: docs/online.md.
"""
