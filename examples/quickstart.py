"""The paper's powertrain (Table 1) and mounts (Table 3) on a synthetic 105-mode chassis basis.

Run: python examples/quickstart.py
"""

import numpy as np

import ptcoupling as ptc

rng = np.random.default_rng(0)
nodes = np.arange(1, 2001)
basis = ptc.ModalBasis(0.02 * rng.standard_normal((6 * nodes.size, 105)),
                       np.linspace(1.0, 60.0, 105), damping=0.02, nodes=nodes)
ixx, iyy, izz, ixy, ixz, iyz = 57.55, 328.14, 335.31, 37.60, -32.77, 8.45
powertrain = ptc.Powertrain(1147.0, [4.61, -0.67, -0.53],
                            [[ixx, -ixy, -ixz], [-ixy, iyy, -iyz], [-ixz, -iyz, izz]])
mounts = [ptc.Mount(p, stiffness=1e6, damping=15000.0, node=n, name=f"mount {i + 1}")
          for i, (p, n) in enumerate(zip([(4.14, -1.01, -0.44), (4.23, -0.15, -0.79),
                                          (5.47, -0.83, -0.35)], (11, 12, 13)))]
model = ptc.CoupledModel(powertrain, mounts, basis)
freqs = np.linspace(0.5, 60.0, 2000)
torque = [0, 0, 0, 220.0, 0, 0]  # 220 N m about x at the CG
exact = model.frequency_response(freqs, torque, outputs=[(500, 3)])
approx = model.frequency_response(freqs, torque, outputs=[(500, 3)], method="second_order")
weak = exact.spectral_radius < 1
err = np.abs(approx.acceleration - exact.acceleration)[:, 0] / np.abs(exact.acceleration[:, 0])
print(f"rho(D) < 1 (weak coupling) at {weak.mean():.0%} of {freqs.size} frequencies")
print(f"second-order vs exact acceleration, weak-coupling band: median error {np.median(err[weak]):.2e}")
print(f"peak mount force {np.abs(exact.mount_forces).max():.1f} N")
