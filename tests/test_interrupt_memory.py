"""Long sweeps stop on Ctrl-C, and sweeps too large for the machine raise MemoryError before
anything is allocated (a Rust allocation failure would abort Python)."""
import os
import signal
import subprocess
import sys

import numpy as np
import pytest

import ptcoupling as ptc


def _model(n=1000):
    rng = np.random.default_rng(0)
    basis = ptc.ModalBasis(rng.uniform(-0.05, 0.05, (24, n)), np.linspace(5, 500, n), damping=0.02,
                           nodes=[1, 2, 3, 4])
    pt = ptc.Powertrain(150.0, [0, 0, 0.2], np.diag([4.0, 8, 9]))
    mounts = [ptc.Mount(p, 1e5, damping=50.0, node=nd)
              for p, nd in (([0.5, 0.3, 0], 1), ([-0.5, 0.3, 0], 2), ([0, -0.4, 0], 3))]
    return ptc.CoupledModel(pt, mounts, basis)


def test_a_sweep_larger_than_memory_raises_memory_error():
    model = _model(n=2000)
    memory = os.sysconf("SC_PAGE_SIZE") * os.sysconf("SC_PHYS_PAGES")
    # Twice this machine's memory of outputs, from a few MB of inputs.
    f = np.linspace(1.0, 400.0, int(2 * memory / ((6 + 2000 + 9) * 16)) + 1)
    # F x (6 + n + 3 Nm) complex values: Q^p, the modal coordinates and the mount forces.
    gib = f.size * (6 + 2000 + 9) * 16 / 2 ** 30
    with pytest.raises(MemoryError, match=rf"the sweep needs {gib:.1f} GiB for its outputs and work arrays, more than this machine's memory"):
        model.frequency_response(f, powertrain_load=[1, 0, 0, 0, 0, 0])
    with pytest.raises(MemoryError, match="the sweep needs"):
        model.load_cases(f, powertrain_loads=np.eye(6))
    # The same sweep without the modal coordinates fits, and the model still works afterwards.
    r = model.frequency_response(f[:100], powertrain_load=[1, 0, 0, 0, 0, 0], outputs=[(1, 3)])
    assert np.isfinite(r.outputs).all()


CHILD = """
import sys, time
sys.path.insert(0, {tests!r})
import numpy as np
import test_interrupt_memory as t
model = t._model()
small = np.linspace(1.0, 400.0, 100_000)
start = time.perf_counter()
model.spectral_radius(small)
one = time.perf_counter() - start
big = np.linspace(1.0, 400.0, 50 * small.size)
start = time.perf_counter()
try:
    print("ready", flush=True)
    model.spectral_radius(big)
except KeyboardInterrupt:
    print("interrupted", time.perf_counter() - start, 50 * one, flush=True)
else:
    print("finished", time.perf_counter() - start, 50 * one, flush=True)
"""


@pytest.mark.skipif(not hasattr(signal, "SIGINT") or os.name != "posix", reason="needs POSIX signals")
def test_ctrl_c_stops_a_long_sweep():
    proc = subprocess.Popen([sys.executable, "-c", CHILD.format(tests=os.path.dirname(__file__))],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        assert proc.stdout.readline().strip() == "ready"
        # Into the long sweep (it runs for about fifty times the small one), then Ctrl-C.
        import time
        time.sleep(1.0)
        proc.send_signal(signal.SIGINT)
        out, err = proc.communicate(timeout=600)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.communicate()
    assert proc.returncode == 0, err
    word, elapsed, full = out.split()
    assert word == "interrupted", out
    # Stopped between chunks, long before the sweep's end.
    assert float(elapsed) < 0.5 * float(full), out
