"""Magnetics: field protocols, magnetization of the deformed cilia, couple.

* :class:`RotatingField`, :class:`OscillatingField`, :class:`EllipticalField`,
  :class:`TableField`, :class:`UniformField`, :class:`FunctionField` -- applied fields;
* :class:`MagneticMaterial` -- susceptibilities and how to read them;
* :class:`RemanentMagnetization` -- a hard-magnetic material's magnetization, fixed in it;
* :class:`IntegralEquationMagnetization` -- full model (all strips, periodic images);
* :class:`LocalMagnetization` -- cheap local thin-strip model;
* :func:`magnetization_model` -- either model by name;
* :func:`magnetic_couple` -- couple per unit length ``(M x B0)_z h``.

Uses numpy and scipy; knows nothing of the beams or the fluid (strips come as arrays).
"""

from ..constants import MU0
from .fields import EllipticalField, FunctionField, OscillatingField, RotatingField, TableField, UniformField
from .magnetization import (
    MAGNETIZATION_MODELS,
    IntegralEquationMagnetization,
    LocalMagnetization,
    MagneticMaterial,
    RemanentMagnetization,
    Strips,
    magnetic_couple,
    magnetization_model,
    rectangle_demagnetisation_factors,
    susceptibility_tensors,
)

__all__ = [
    "MU0",
    "EllipticalField",
    "OscillatingField",
    "RemanentMagnetization",
    "TableField",
    "FunctionField",
    "IntegralEquationMagnetization",
    "LocalMagnetization",
    "MagneticMaterial",
    "RotatingField",
    "Strips",
    "UniformField",
    "MAGNETIZATION_MODELS",
    "magnetic_couple",
    "magnetization_model",
    "rectangle_demagnetisation_factors",
    "susceptibility_tensors",
]
