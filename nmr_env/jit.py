"""Compiler options shared by the kernels of the physics-step hot loop.

- ``error_model="numpy"``: a division by zero gives inf/nan, which the engine reports as a
  diverged team, instead of a zero test on every division;
- no fast-math flags at all: the engine's loops over robots run partly vectorised and partly
  scalar (the remainder lanes, or a single env's four followers), and both must round alike
  for a team's trajectory not to depend on where in the batch it sits. Reciprocal divisions
  (``arcp``) and multiply-add contraction are each applied differently to vector and scalar
  code by the backend; the hot loops divide by precomputed constants where it matters instead.

Every kernel that runs per robot and physics step uses :data:`HOT`; the small helpers inside
the engine's robot loops use :data:`HOT_INLINE` (inlined by numba, which is what lets LLVM
vectorise those loops).
"""

HOT = {"cache": True, "error_model": "numpy"}
HOT_INLINE = {**HOT, "inline": "always"}
