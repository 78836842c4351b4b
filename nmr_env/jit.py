"""Compiler options shared by the kernels of the physics-step hot loop.

- ``error_model="numpy"``: a division by zero gives inf/nan, which the engine reports as a
  diverged team, instead of a zero test on every division;
- ``fastmath={"arcp", "contract"}``: divisions by the same value share one reciprocal and
  multiply-adds fuse. Both change results in the last bits only; neither lets the compiler
  assume away NaN or inf (which the divergence checks need) or reorder sums.

Every kernel that runs per robot and physics step uses :data:`HOT`, so the single env, the
vector env and :func:`nmr_env.scenario.simulate` run the same machine code.
"""

HOT = {"cache": True, "error_model": "numpy", "fastmath": {"arcp", "contract"}}
