"""Spectra in scene files → linear sRGB, as Mitsuba 3's RGB variants convert them.

A spectrum given as `wavelength:value` pairs (or a file of such pairs) is piecewise linear
between its wavelengths and zero outside them. Mitsuba 3.9.1 (`spectrum_list_to_srgb`)
integrates it against the CIE 1931 colour-matching functions with a 1000-point rule over
360-830 nm, scales so that a unit spectrum has luminance 1 (`MI_CIE_Y_NORMALIZATION`) and maps
XYZ to linear sRGB (Rec. 709 primaries). Reflectances and other non-emission properties are
weighted by the D65 illuminant (so a flat reflectance of 0.5 stays grey, 0.5), emission is not;
reflectances are clamped to [0, 1], and every value to be non-negative, with a warning.
A `blackbody` emission spectrum is Planck's law in W m⁻² sr⁻¹ nm⁻¹ on 360-830 nm (Mitsuba's
`BlackBodySpectrum`), converted like any emission spectrum, i.e. the colour a spectral render
of it shows. (Mitsuba's RGB variants load a blackbody but cannot evaluate it.)
"""

from __future__ import annotations

import dataclasses

import numpy as np

from ._cie import CIE_TABLE

__all__ = ["SampledSpectrum", "blackbody", "to_srgb"]

CIE_MIN, CIE_MAX = 360.0, 830.0
_STEPS = 1000
_Y_NORMALIZATION = 1.0 / 106.7502593994140625  # Mitsuba's: a unit spectrum has luminance 1
_D65_NORMALIZATION = 1.0 / 98.99741751876255  # Mitsuba's: D65 has luminance 1
_XYZ_TO_SRGB = np.array([[3.240479, -1.537150, -0.498535],
                         [-0.969256, 1.875991, 0.041556],
                         [0.055648, -0.204043, 1.057311]])

_TABLE = np.array(CIE_TABLE, dtype=np.float64)
_GRID = CIE_MIN + np.arange(_STEPS) / (_STEPS - 1) * (CIE_MAX - CIE_MIN)  # Mitsuba's rule
_XYZ = np.stack([np.interp(_GRID, _TABLE[:, 0], _TABLE[:, k]) for k in (1, 2, 3)], axis=-1)
_D65 = np.interp(_GRID, _TABLE[:, 0], _TABLE[:, 4]) * _D65_NORMALIZATION


@dataclasses.dataclass(frozen=True)
class SampledSpectrum:
    """A spectrum as `wavelength:value` pairs (nm, strictly increasing, at least two)."""

    wavelengths: tuple[float, ...]
    values: tuple[float, ...]

    def __post_init__(self):
        w = np.asarray(self.wavelengths, float)
        if len(w) < 2 or len(w) != len(self.values):
            raise ValueError("a spectrum needs at least two wavelength:value pairs")
        if np.any(np.diff(w) <= 0):
            raise ValueError("wavelengths must be strictly increasing")


def to_srgb(spectrum: SampledSpectrum, *, emission: bool,
            bounded: bool) -> tuple[tuple[float, float, float], bool]:
    """Linear sRGB of `spectrum` (see the module). Returns `(rgb, clamped)`."""
    w = np.asarray(spectrum.wavelengths, float)
    v = np.asarray(spectrum.values, float)
    inside = (_GRID >= w[0]) & (_GRID <= w[-1])
    weight = np.interp(_GRID, w, v) * inside * (1.0 if emission else _D65)
    xyz = weight @ _XYZ * ((CIE_MAX - CIE_MIN) / _STEPS) * _Y_NORMALIZATION
    rgb = _XYZ_TO_SRGB @ xyz
    clamped_rgb = np.clip(rgb, 0.0, 1.0 if bounded else np.inf)
    return tuple(float(c) for c in clamped_rgb), bool(np.any(clamped_rgb != rgb))


def blackbody(temperature: float) -> SampledSpectrum:
    """Planck's law at `temperature` kelvin, W m⁻² sr⁻¹ nm⁻¹, sampled on the conversion's
    own grid (so its piecewise-linear reading is exact there)."""
    h, c, k = 6.62607015e-34, 2.99792458e8, 1.380649e-23  # SI 2019, exact
    lam = _GRID * 1e-9
    radiance = 2 * h * c**2 / lam**5 / np.expm1(h * c / (lam * k * temperature)) * 1e-9
    return SampledSpectrum(tuple(_GRID.tolist()), tuple(radiance.tolist()))
