"""How far apart the magnetization models and susceptibility readings are for the reference cilium.

Static equilibrium of the reference cilium (L = 100 um, h 2 -> 1 um, E = 1 MPa) in a uniform
22.6 mT field at several angles, for each (model, reading). Prints tip positions in
units of L and the difference to the integral-equation/intrinsic reference.

Run:  python benchmarks/compare_magnetics_models.py
"""

import numpy as np

from magcilia.magnetics import MagneticMaterial
from magcilia.statics import static_shape

L = 100e-6


def main(angles_deg=(30, 60, 100, 135), field=22.6e-3):
    variants = [("integral", "intrinsic"), ("local", "intrinsic"), ("integral", "apparent"), ("local", "apparent")]
    print(f"field {field * 1e3:.1f} mT; tip (x, y)/L and distance to integral/intrinsic, /L")
    for angle in angles_deg:
        tips = {}
        for model, reading in variants:
            shape = static_shape(field_strength=field, field_angle=np.deg2rad(angle),
                                 material=MagneticMaterial(4.6, 0.8, reading), model=model)
            tips[(model, reading)] = shape.tip / L
        ref = tips[("integral", "intrinsic")]
        for key, tip in tips.items():
            print(f"  {angle:4d} deg  {key[0]:9s} {key[1]:10s}  ({tip[0]:+.4f}, {tip[1]:+.4f})"
                  f"   {np.hypot(*(tip - ref)):.4f}")


if __name__ == "__main__":
    main()
