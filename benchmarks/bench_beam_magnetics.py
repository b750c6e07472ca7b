"""Benchmark: per-step cost of the beam step relation and the magnetization, 6 cilia x 40 elements.

Run:  python benchmarks/bench_beam_magnetics.py
"""

import time

import numpy as np

from magcilia.beam import BeamState, CiliaBeams, CiliumGeometry, Newmark, step_relation
from magcilia.magnetics import (
    IntegralEquationMagnetization,
    LocalMagnetization,
    MagneticMaterial,
    RotatingField,
    Strips,
    magnetic_couple,
)

L = 100e-6


def timed(f, repeat=30):
    f()
    t0 = time.perf_counter()
    for _ in range(repeat):
        f()
    return (time.perf_counter() - t0) / repeat


def main(n_cilia=6, n_elements=40):
    pitch = 1.67 * L
    beams = CiliaBeams(CiliumGeometry(), n_elements, [[(i + 0.5) * pitch, 2e-7] for i in range(n_cilia)])
    rng = np.random.default_rng(0)
    q = beams.q_rest.copy()
    bend = np.cumsum(rng.normal(size=(n_cilia, n_elements)) * 0.04 + 0.03, axis=1)
    q[:, 1:, 0] = q[:, :1, 0] + np.cumsum(np.cos(bend), axis=1) * beams.l0
    q[:, 1:, 1] = q[:, :1, 1] + np.cumsum(np.sin(bend), axis=1) * beams.l0
    q[:, 1:, 2] = bend
    state = BeamState(q, np.zeros((n_cilia, beams.n_free)), np.zeros((n_cilia, beams.n_free)))
    scheme = Newmark(1e-6)
    field = RotatingField.metachronal(22.6e-3, 0.02, n_cilia, 2 * np.pi / n_cilia)(0.004)
    strips = Strips.from_nodes(q[..., :2], beams.element_thickness)
    material = MagneticMaterial()
    integral = IntegralEquationMagnetization(material, period=n_cilia * pitch)
    local = LocalMagnetization(material)
    external = np.zeros((n_cilia, beams.n_free))

    t_relation = timed(lambda: step_relation(beams, scheme, state, external))
    rel = step_relation(beams, scheme, state, external)
    t_solve = timed(lambda: rel.velocities())
    t_integral = timed(lambda: magnetic_couple(integral.magnetization(strips, field), field, strips))
    t_local = timed(lambda: magnetic_couple(local.magnetization(strips, field), field, strips))
    print(f"{n_cilia} cilia x {n_elements} elements")
    print(f"beam step relation (mass, tangent, forces) : {t_relation * 1e3:7.2f} ms")
    print(f"beam velocity solve (no fluid)             : {t_solve * 1e3:7.2f} ms")
    print(f"magnetization + couple, integral equation  : {t_integral * 1e3:7.2f} ms")
    print(f"magnetization + couple, local model        : {t_local * 1e3:7.3f} ms")


if __name__ == "__main__":
    main()
