"""The stages of one physics sample, in the order the engine runs them.

Each stage is a compiled function over a block of lanes (:mod:`nmr_env.engine`) that writes the
rows :mod:`nmr_env.layout` declares it owns, and reads rows of the stages before it:

1. :mod:`~nmr_env.stages.sense` -- own velocities, the parent's position in the own frame,
   distance and bearing (eqs. 4-6), the errors (9), the stop code of (7)-(8);
2. :mod:`~nmr_env.stages.communicate` -- what the follower knows of its parent (``v_j``,
   ``omega_j``, ``psi_j``; of the leader for its followers) and the relative heading ``gamma``;
3. :mod:`~nmr_env.stages.control` -- the expert's measurement and its kernel (the command ``w``);
4. :mod:`~nmr_env.stages.actuate` -- command plus residual through the trigger rule (26)-(29);
5. :mod:`~nmr_env.stages.account` -- episode metrics and the reward's per-period sums;
6. :mod:`~nmr_env.stages.integrate` -- one RK4 step of eq. 1 per plant, wheel disturbances added.

The engine runs 1-2 once more after the last sample of a call, for the observation. A stage with
variants (today: :mod:`~nmr_env.stages.communicate`) takes the variant's code, fixed when the
engine is built.
"""
