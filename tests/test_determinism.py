"""The same trajectories on every machine: the reference episodes of ``python -m nmr_env selftest``
hash to the committed values natively (the prebuilt kernels and kernels compiled for this host),
under numba's portable target, with numpy's SIMD dispatch disabled and with the JIT off; the
compiled loops really are vectorised natively and really are not under the portable target."""

from __future__ import annotations

import json
import os
import subprocess
import sys

import pytest
from numba import config

from nmr_env import selftest

COMMITTED = json.loads(selftest.COMMITTED.read_text())
pytestmark = pytest.mark.skipif(config.DISABLE_JIT, reason="runs the compiled engine (the JIT-off case is below)")

_ASM = """
import numpy as np, numba
from numba import njit
from nmr_env import detmath

@njit(cache=False, error_model="numpy")
def rows(a, out):
    for i in range(a.size):
        out[i] = detmath.sin(a[i]) + detmath.exp(a[i])

a = np.ones(64)
rows(a, np.empty(64))
asm = rows.inspect_asm(rows.signatures[0])
print(numba.config.CPU_NAME or "host", "ymm" in asm, "xmm" in asm)
"""


def _run(env_extra: dict[str, str], *args: str) -> subprocess.CompletedProcess:
    env = {**os.environ, **env_extra}
    return subprocess.run([sys.executable, *args], capture_output=True, text=True, env=env, timeout=900)


def test_native_episodes_hash_to_the_committed_values():
    # this process's kernels: the prebuilt ones (x86-64-v3) when they fit this machine, else the host's
    assert selftest.run_cases(short=False) == COMMITTED["full"]
    assert selftest.run_cases(short=True) == COMMITTED["short"]


@pytest.mark.slow
def test_kernels_compiled_for_this_host_give_the_same_episodes(tmp_path):
    """The other native code: compiled here for this CPU, as on a machine the prebuilt kernels do not
    fit (nmr_env.prebuilt); a fresh cache, so nothing of the prebuilt archive is loaded."""
    run = _run({"NMR_ENV_PREBUILT": "0", "NUMBA_CACHE_DIR": str(tmp_path)}, "-m", "nmr_env", "selftest")
    assert run.returncode == 0, run.stdout + run.stderr
    assert "prebuilt kernels: not installed: NMR_ENV_PREBUILT=0" in run.stderr  # it did compile


def _host_has_avx2() -> bool:
    import llvmlite.binding as llvm

    return "+avx2" in llvm.get_host_cpu_features().flatten().split(",")


@pytest.mark.slow  # compiles the whole engine for the generic CPU (about 50 s), as the host test above does
def test_portable_target_gives_the_same_episodes():
    # the subprocess must really compile for the generic CPU: its loops then use no AVX register
    probe = _run({"NUMBA_CPU_NAME": "generic"}, "-c", _ASM)
    assert probe.returncode == 0, probe.stderr
    assert probe.stdout.split() == ["generic", "False", "True"], probe.stdout
    run = _run({"NUMBA_CPU_NAME": "generic"}, "-m", "nmr_env", "selftest")
    assert run.returncode == 0, run.stdout + run.stderr


@pytest.mark.skipif(not _host_has_avx2(), reason="the vectorisation check needs an AVX2 host")
def test_native_loops_are_vectorised():
    probe = _run({}, "-c", _ASM)
    assert probe.returncode == 0, probe.stderr
    assert probe.stdout.split()[1] == "True", "the detmath loop did not vectorise to AVX registers"


def test_numpy_without_its_simd_dispatch_gives_the_same_episodes():
    from numpy._core._multiarray_umath import __cpu_dispatch__, __cpu_features__

    enabled = [name for name in __cpu_dispatch__ if __cpu_features__.get(name)]
    if not enabled:
        pytest.skip("numpy dispatches no SIMD extension on this host")
    run = _run({"NPY_DISABLE_CPU_FEATURES": " ".join(enabled)}, "-m", "nmr_env", "selftest")
    assert run.returncode == 0, run.stdout + run.stderr


def test_plain_python_gives_the_same_short_episodes():
    run = _run({"NUMBA_DISABLE_JIT": "1"}, "-m", "nmr_env", "selftest", "--short")
    assert run.returncode == 0, run.stdout + run.stderr
