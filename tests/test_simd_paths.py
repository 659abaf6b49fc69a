"""Every vector-kernel path (AVX-512, AVX2+FMA, baseline) against the dense numpy solve.

The kernels pick the best instruction set of the CPU once per process; `PTCOUPLING_SIMD` lowers
it, so each path runs in a subprocess of its own. Paths the CPU lacks fall back to a lower one,
which `simd_level()` reports.
"""
import os
import pathlib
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


@pytest.mark.parametrize("level, expected", [("avx512", {"avx512", "avx2+fma", "baseline"}),
                                             ("avx2", {"avx2+fma", "baseline"}),
                                             ("baseline", {"baseline"})])
def test_kernel_path_matches_dense_solution(level, expected):
    env = dict(os.environ, PTCOUPLING_SIMD=level)
    proc = subprocess.run([sys.executable, "-c", SCRIPT.format(tests=str(TESTS))], env=env,
                          capture_output=True, text=True, timeout=600)
    assert proc.returncode == 0, proc.stderr[-3000:]
    assert proc.stdout.split()[0] in expected
