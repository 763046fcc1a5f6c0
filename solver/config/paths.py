"""The validation paths: strain paths the model was not fitted to.

One job: the ``ValidationPath`` model and the catalogue of built-in paths,
which turns a ``ValidationPath`` into the ``StrainLeg``
list that the DEM runs and the model is integrated along, and name the
abscissa its curves are plotted against.  Defaults run at the quasi-static
rate of the identification tests: every shear leg at the pure-shear default's
peak rate (gamma 0.1 in 5 s, half cosine: pi/2 * 0.02 /s, inertial number
1.6e-4 at p0 = 100 N/m) and every volumetric leg at the isotropic default's
(eps_v 0.01 in 1 s: half that rate); ``duration`` rescales all legs of a path
together.

=================  ======================================================  ===========
name               path (compression positive)                             abscissa
=================  ======================================================  ===========
shear_reversal     pure shear to gamma = +a (a = 0.05), then back through  gamma
                   zero to -a
cyclic_shear       pure shear to +a (a = 0.02), three cycles between -a    gamma
                   and +a, back to 0
biaxial            eps_yy to a (a = 0.05) under strain control while       eps_yy
                   sigma_xx is held at p0 by the box dynamics (drained
                   biaxial test, eqs. 7-8 on x)
iso_after_shear    pure shear to gamma = a (a = 0.05), then isotropic      path_strain
                   compression by eps_v = b (b = 0.005) at constant gamma
iso_unloading      isotropic compression to eps_v = a (a = 0.01), back to  eps_v
                   0
=================  ======================================================  ===========

``path_strain`` is the arc length of the path in the (eps_v, gamma) plane,
sum of sqrt(d eps_v^2 + d gamma^2), which increases along any path.
"""
from __future__ import annotations

from typing import Optional

from pydantic import Field, model_validator

from ..errors import ConfigError
from .material import _Frozen
from .strain import StrainLeg

__all__ = ["ValidationPath", "BUILTIN_PATHS", "VALIDATION_NAMES", "path_legs", "path_abscissa",
           "parse_validation_names"]

#: name -> (default amplitude a, default secondary amplitude b or None,
#: default duration [s], abscissa, one-line description)
BUILTIN_PATHS = {
    "shear_reversal": (0.05, None, 7.5, "gamma", "pure shear to gamma = +a, then back through 0 to -a"),
    "cyclic_shear": (0.02, None, 14.0, "gamma", "three cycles of pure shear between gamma = +a and -a"),
    "biaxial": (0.05, None, 2.5, "eps_yy", "eps_yy to a with sigma_xx held at p0 (drained biaxial)"),
    "iso_after_shear": (0.05, 0.005, 3.0, "path_strain",
                        "pure shear to gamma = a, then isotropic compression by eps_v = b at constant gamma"),
    "iso_unloading": (0.01, None, 2.0, "eps_v", "isotropic compression to eps_v = a and back to 0"),
}
VALIDATION_NAMES = tuple(BUILTIN_PATHS)


def _shear(d_gamma: float, duration: float):
    return StrainLeg(d_eps_xx=d_gamma, d_eps_yy=-d_gamma, duration=duration)


def _iso(d_eps_v: float, duration: float):
    return StrainLeg(d_eps_xx=d_eps_v, d_eps_yy=d_eps_v, duration=duration)


def path_legs(name: str, amplitude: float, secondary: float | None, duration: float, p0: float) -> list:
    """The legs of built-in path ``name``: amplitudes a (and b), total
    ``duration`` [s] shared by the legs in proportion to their default times,
    ``p0`` [N/m] the held stress of ``biaxial``."""
    a = amplitude
    if name == "shear_reversal":
        return [_shear(a, duration / 3.0), _shear(-2.0 * a, 2.0 * duration / 3.0)]
    if name == "cyclic_shear":
        unit = duration / 14.0
        legs = [_shear(a, unit)]
        for k in range(6):
            legs.append(_shear(-2.0 * a if k % 2 == 0 else 2.0 * a, 2.0 * unit))
        legs.append(_shear(-a, unit))
        return legs
    if name == "biaxial":
        return [StrainLeg(d_eps_yy=a, sigma_xx=p0, duration=duration)]
    if name == "iso_after_shear":
        return [_shear(a, duration * 5.0 / 6.0), _iso(secondary, duration / 6.0)]
    if name == "iso_unloading":
        return [_iso(a, duration / 2.0), _iso(-a, duration / 2.0)]
    raise KeyError(name)


def path_abscissa(name: str, legs) -> str:
    """The curve a path is plotted against: the built-in's, else gamma for
    pure-shear legs only, eps_v for isotropic legs only, eps_yy or eps_xx for a
    path whose other axis is stress-controlled, path_strain otherwise."""
    if name in BUILTIN_PATHS:
        return BUILTIN_PATHS[name][3]
    kinds = set()
    for leg in legs:
        if leg.sigma_xx is not None or leg.sigma_yy is not None:
            kinds.add("eps_yy" if leg.sigma_xx is not None else "eps_xx")
        elif leg.d_eps_xx is not None and leg.d_eps_yy is not None:
            if leg.d_eps_xx == -leg.d_eps_yy:
                kinds.add("gamma")
            elif leg.d_eps_xx == leg.d_eps_yy:
                kinds.add("eps_v")
            else:
                kinds.add("path_strain")
        else:
            kinds.add("path_strain")
    return kinds.pop() if len(kinds) == 1 else "path_strain"


def parse_validation_names(text: str) -> tuple[str, ...]:
    """``"all"`` or comma-separated built-in path names (the CLI's
    ``--validate``) as a tuple; an unknown name raises ConfigError naming the
    allowed ones."""
    names = [part.strip() for part in text.split(",") if part.strip()]
    if names == ["all"]:
        return VALIDATION_NAMES
    unknown = [name for name in names if name not in BUILTIN_PATHS]
    if unknown or not names:
        raise ConfigError(f"--validate: unknown path(s) {unknown or [text]}; allowed: all, or a comma-separated "
                          f"list of {', '.join(VALIDATION_NAMES)}")
    return tuple(dict.fromkeys(names))


class ValidationPath(_Frozen):
    """A strain path on which the identified model is validated against the
    DEM (the catalogue above): a built-in ``name`` with optional ``amplitude``,
    ``secondary_amplitude`` and ``duration``, or any ``legs`` under a name of
    your own.  Runs on the identification's packings (realization r on
    packing r)."""

    name: str = Field(..., pattern=r"^[a-z][a-z0-9_]{0,39}$",
                      description=f"built-in path ({', '.join(BUILTIN_PATHS)}) or, with legs, a name of "
                                  "your own (lower case, digits, _)")
    amplitude: Optional[float] = Field(None, gt=0, le=0.5, description="strain amplitude a of a built-in path [-]")
    secondary_amplitude: Optional[float] = Field(
        None, gt=0, le=0.5, description="second amplitude b (iso_after_shear: the isotropic eps_v) [-]")
    duration: Optional[float] = Field(None, gt=0, le=1e5, description="total duration of a built-in path [s]")
    legs: Optional[list[StrainLeg]] = Field(None, min_length=1, max_length=1000,
                                            description="explicit strain path (a custom path)")
    n_records: int = Field(200, ge=2, le=100_000, description="recorded points over the whole path")

    @model_validator(mode="after")
    def _builtin_or_custom(self):
        if self.legs is None and self.name not in BUILTIN_PATHS:
            raise ValueError(f"validation path {self.name!r} is not built in ({', '.join(BUILTIN_PATHS)}); "
                             "give its legs for a custom path")
        if self.legs is not None and self.name in BUILTIN_PATHS:
            raise ValueError(f"{self.name!r} is a built-in path: give amplitude/duration, or legs under another name")
        if self.legs is not None and any(v is not None for v in (self.amplitude, self.secondary_amplitude,
                                                                 self.duration)):
            raise ValueError("amplitude, secondary_amplitude and duration apply to built-in paths only")
        return self

    def resolved_legs(self, p0: float, time_scale: float = 1.0) -> list[StrainLeg]:
        """The path as legs (``p0``: the held stress of ``biaxial`` [N/m];
        ``time_scale`` multiplies the default duration of a built-in path)."""
        if self.legs is not None:
            return list(self.legs)
        a, b, duration = BUILTIN_PATHS[self.name][:3]
        return path_legs(self.name, self.amplitude or a, self.secondary_amplitude or b,
                         self.duration or duration * time_scale, p0)

    @property
    def abscissa(self) -> str:
        """The curve this path is plotted against (``path_abscissa``)."""
        return path_abscissa(self.name, self.legs or [])
