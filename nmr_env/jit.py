"""Compiler options shared by the kernels of the physics-step hot loop.

- ``error_model="numpy"``: a division by zero gives inf/nan, which the engine reports as a
  diverged team, instead of a zero test on every division;
- ``fastmath={"arcp"}``: divisions by the same value share one reciprocal. That changes
  results in the last bit only and lets the compiler assume away neither NaN nor inf (which
  the divergence checks need). Multiply-add contraction is left off on purpose: the engine's
  loops over robots run partly vectorised and partly scalar (the remainder lanes), and both
  must round alike for a team's trajectory not to depend on where in the batch it sits.

Every kernel that runs per robot and physics step uses :data:`HOT`; the small helpers inside
the engine's robot loops use :data:`HOT_INLINE` (inlined by numba, which is what lets LLVM
vectorise those loops).
"""

HOT = {"cache": True, "error_model": "numpy", "fastmath": {"arcp"}}
HOT_INLINE = {**HOT, "inline": "always"}
