"""How far apart the magnetization models and susceptibility readings are for the reference cilium.

Static equilibrium of the reference cilium (L = 100 um, h 2 -> 1 um, E = 1 MPa, 40
elements) in a uniform 22.6 mT field at field angles that lift it off the wall, for each
(model, reading): the tip position in units of L and its distance to the
integral-equation / intrinsic result. ``--json`` writes the table for the magnetics page.

Run:  python benchmarks/compare_magnetics_models.py [--json docs/figures/magnetics/models.json]
"""

import argparse
import json
from pathlib import Path

import numpy as np

from magcilia.magnetics import MagneticMaterial
from magcilia.statics import static_shape

L = 100e-6
VARIANTS = [("integral", "intrinsic"), ("local", "intrinsic"), ("integral", "apparent"), ("local", "apparent")]


def main(angles_deg=(30, 60, 80, 85), field=22.6e-3) -> list[dict]:
    rows = []
    for angle in angles_deg:
        tips = {}
        for model, reading in VARIANTS:
            shape = static_shape(field_strength=field, field_angle=np.deg2rad(angle),
                                 material=MagneticMaterial(4.6, 0.8, reading), model=model)
            tips[(model, reading)] = shape.tip / L
        ref = tips[VARIANTS[0]]
        for (model, reading), tip in tips.items():
            rows.append({"angle_deg": angle, "model": model, "reading": reading, "tip_over_L": tip.tolist(),
                         "distance_over_L": float(np.hypot(*(tip - ref)))})
    return rows


if __name__ == "__main__":
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--json", type=Path, default=None)
    a = ap.parse_args()
    rows = main()
    for r in rows:
        x, y = r["tip_over_L"]
        print(f"{r['angle_deg']:4d} deg  {r['model']:9s} {r['reading']:10s}  ({x:+.4f}, {y:+.4f})   "
              f"{r['distance_over_L']:.4f}")
    if a.json is not None:
        a.json.parent.mkdir(parents=True, exist_ok=True)
        a.json.write_text(json.dumps(rows, indent=2))
