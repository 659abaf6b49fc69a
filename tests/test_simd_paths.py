"""Every vector-kernel path (AVX-512, AVX2+FMA, baseline) against the dense numpy solve.

The kernels pick the best instruction set of the CPU once per process; `PTCOUPLING_SIMD` lowers
it, so each path runs in a subprocess of its own. A path the CPU lacks (read from /proc/cpuinfo,
independently of the package) is skipped with that reason; under CI=true an x86-64 machine
without AVX2 fails, since every CI machine has it (some have AVX-512 too).
"""
import os
import pathlib
import platform
import re
import subprocess
import sys

import pytest

TESTS = pathlib.Path(__file__).parent
SCRIPT = """
import sys
sys.path.insert(0, {tests!r})
import numpy as np
import ptcoupling as ptc
from ptcoupling import _native
import reference as ref
import test_exact as te

print(_native.simd_level())
for case in ("diag_beta", "large_basis", "four_mounts"):
    model = ref.random_model(**te.CASES[case])
    freqs = np.linspace(0.5, 80.0, 203)  # not a multiple of the 8-frequency batches
    Fp, cl = ref.random_loads(7, model, freqs.size)
    te.check_against_dense(ptc, model, freqs, Fp, cl, te.outputs_for(model), method="exact")
# The outputs without the modal array, through the output receptance (1 output) and Phi_o q (12).
model = ref.random_model(**te.CASES["large_basis"])
pm = ref.to_package(model, ptc)
freqs = np.linspace(0.5, 80.0, 203)
load = np.array([10.0, -5.0, 3.0, 220.0, 1.0, -2.0], dtype=complex)
Q, q = ref.solve_dense(model, freqs, load)
for k in (1, 12):
    outs = [(int(node), comp) for node in model.nodes for comp in range(1, 7)][:k]
    r = pm.frequency_response(freqs, powertrain_load=load, outputs=outs, modal=False)
    ref.assert_close(r.outputs, ref.outputs(model, q, outs), 1e-10, "%d outputs, modal=False" % k)
"""


#: The CPU flags each path needs, and the name `simd_level()` gives it.
PATHS = {"avx512": ({"avx512f", "avx512dq", "avx512vl", "avx2", "fma"}, "avx512"),
         "avx2": ({"avx2", "fma"}, "avx2+fma"),
         "baseline": (set(), "baseline")}


def _cpu_flags():
    """The CPU's feature flags from /proc/cpuinfo, or None where there is no such file."""
    try:
        text = pathlib.Path("/proc/cpuinfo").read_text()
    except OSError:
        return None
    m = re.search(r"^flags\s*:\s*(.*)$", text, re.M)
    return set(m.group(1).split()) if m else None


@pytest.mark.parametrize("level", list(PATHS))
def test_kernel_path_matches_dense_solution(level):
    needs, name = PATHS[level]
    flags = _cpu_flags()
    if flags is not None and not needs <= flags:
        if level == "avx2" and os.environ.get("CI") == "true" and platform.machine() == "x86_64":
            pytest.fail("CI=true: this x86-64 CPU lacks AVX2+FMA, so the vector kernels are not tested")
        pytest.skip(f"this CPU lacks {sorted(needs - flags)}: the {level} path cannot run here")
    env = dict(os.environ, PTCOUPLING_SIMD=level)
    proc = subprocess.run([sys.executable, "-c", SCRIPT.format(tests=str(TESTS))], env=env,
                          capture_output=True, text=True, timeout=600)
    assert proc.returncode == 0, proc.stderr[-3000:]
    ran = proc.stdout.split()[0]
    print(f"PTCOUPLING_SIMD={level}: the kernels ran {ran}")
    if flags is None:
        assert ran in {n for _, n in PATHS.values()}
    else:
        assert ran == name, f"PTCOUPLING_SIMD={level} on a CPU that has it ran {ran}"
