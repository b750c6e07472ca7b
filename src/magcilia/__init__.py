"""magcilia: magnetic artificial cilia pumping fluid in a periodic microchannel.

The package is organised one module per physical model:

* :mod:`magcilia.fluid`     -- Stokes flow in the periodic channel (Taylor-Hood Q2/Q1),
  point-force interpolation, flux functional and the precomputed mobility;
* :mod:`magcilia.beam`      -- geometrically nonlinear tapered beams, Newmark stepping, wall contact;
* :mod:`magcilia.magnetics` -- field protocols and magnetization of the deformed cilia.

The physics modules never import each other. All interfaces are in SI units and,
in this 2-D model, per unit depth.
"""

from importlib.metadata import PackageNotFoundError, version

try:
    __version__ = version("magcilia")
except PackageNotFoundError:  # running from a source tree without installation
    __version__ = "0.0.0+unknown"

__all__ = ["__version__"]
