"""Strain paths: ``StrainLeg``, the element tests (``TestConfig``), the test
and strain names, and the leg schedule in whole steps.  The validation paths
built from legs are ``solver.config.paths``."""
from __future__ import annotations

from typing import Literal, Optional

from pydantic import Field, model_validator

from .material import _Frozen

__all__ = ["StrainLeg", "TestConfig", "TEST_NAMES", "TestName", "STRAIN_NAMES", "StrainName",
           "PARAMETER_NAMES", "PARAMETER_UNITS", "MAX_SNAPSHOTS", "DEFAULT_STRAIN", "DEFAULT_DURATION",
           "leg_steps"]


class StrainLeg(_Frozen):
    """One leg of a diagonal deformation path.

    Each axis is either strain-controlled (``d_eps_xx`` given: the logarithmic
    strain increment, compression positive, following the profile) or
    stress-controlled (``sigma_xx`` given: target stress [N/m] for the box
    dynamics of eqs. 7-8) or held fixed (neither given).
    """

    d_eps_xx: Optional[float] = Field(None, ge=-2.0, le=2.0, description="strain increment of the x axis (compression positive)")
    d_eps_yy: Optional[float] = Field(None, ge=-2.0, le=2.0, description="strain increment of the y axis (compression positive)")
    sigma_xx: Optional[float] = Field(None, ge=0, le=1e9, description="target sigma_xx for a stress-controlled x axis [N/m]")
    sigma_yy: Optional[float] = Field(None, ge=0, le=1e9, description="target sigma_yy for a stress-controlled y axis [N/m]")
    duration: float = Field(..., gt=0, le=1e5, description="duration T of the leg [s]")
    profile: Literal["half_cosine", "linear"] = Field("half_cosine", description="strain profile: eps_max (1 - cos(pi t/T))/2 or linear")

    @model_validator(mode="after")
    def _one_control_per_axis(self):
        for axis in ("xx", "yy"):
            if getattr(self, f"d_eps_{axis}") is not None and getattr(self, f"sigma_{axis}") is not None:
                raise ValueError(f"axis {axis}: give either d_eps_{axis} or sigma_{axis}, not both")
        return self


#: The element tests (docs/physics.md section 4.3) and the strain each is plotted and
#: fitted against (docs/physics.md section 5).  ``TestName`` is their type.
TEST_NAMES = ("isotropic", "pure_shear")
TestName = Literal["isotropic", "pure_shear"]
STRAIN_NAMES = {"isotropic": "eps_v", "pure_shear": "gamma"}
StrainName = Literal["eps_v", "gamma"]

#: The identified parameters of the Magnanimo-Luding model and their SI units.
PARAMETER_NAMES = ("B", "G", "s_max", "A_max", "beta_a", "A0")
PARAMETER_UNITS = {"B": "N/m", "G": "N/m", "s_max": "1", "A_max": "N/m", "beta_a": "1", "A0": "N/m"}

#: Snapshot bound: a snapshot costs about 90 bytes per particle plus 95 per
#: contact as JSON at full precision (measured: ~0.3 MB for 1000 disks), so at
#: most 50 * 0.3 = 15 MB per 1000-disk realization.
MAX_SNAPSHOTS = 50

#: Quasi-static defaults.  Inertial number I = gamma_dot d_mean sqrt(rho/p):
#: with the peak rate of the half cosine, pi/2 * strain/T, the pure shear
#: default gives I = 1.6e-4 at p = 100 N/m and the isotropic one 8e-5.
DEFAULT_STRAIN = {"isotropic": 0.01, "pure_shear": 0.1}
DEFAULT_DURATION = {"isotropic": 1.0, "pure_shear": 5.0}


class TestConfig(_Frozen):
    """A strain-controlled element test from a prepared packing (docs/physics.md section 4.3).

    ``isotropic``: eps_xx = eps_yy = eps_v(t); ``pure_shear``: eps_xx = -eps_yy
    = gamma(t) (horizontal compression, gamma > 0, constant area).  ``legs``,
    when given, replace the single leg: any sequence of diagonal legs
    (loading, unloading, cycles, mixed control).
    """

    __test__ = False  # not a pytest class

    test: TestName = Field("pure_shear", description="element test")
    strain: Optional[float] = Field(
        None, ge=-1.0, le=1.0,
        description="target eps_v (isotropic) or gamma (pure shear); default "
                    f"{DEFAULT_STRAIN['isotropic']:g} / {DEFAULT_STRAIN['pure_shear']:g}",
    )
    duration: Optional[float] = Field(
        None, gt=0, le=1e5,
        description="time T to reach the target strain [s]; default "
                    f"{DEFAULT_DURATION['isotropic']:g} s / {DEFAULT_DURATION['pure_shear']:g} s (quasi-static)",
    )
    legs: Optional[list[StrainLeg]] = Field(None, min_length=1, max_length=1000, description="explicit strain path (overrides test/strain/duration)")
    n_records: int = Field(200, ge=1, le=100_000, description="number of recorded points over the whole path (evenly spaced in time)")
    snapshots: int = Field(
        0, ge=0, le=MAX_SNAPSHOTS,
        description="number of packing snapshots (positions, radii, contacts and forces), evenly spaced over the records",
    )
    box_mass: Optional[float] = Field(
        None, gt=0, le=1e9,
        description="box mass m_L for stress-controlled axes [kg]; default 1e-3 of the total particle mass, "
                    "at most that of 1000 such disks, as in the preparation (a box of the order of the particle mass oscillates by several %)",
    )
    gamma_L: float = Field(10.0, ge=0, le=1e9, description="box damping for stress-controlled axes [N s/m]")

    def steps(self, dt: float) -> list[int]:
        """Steps of each leg at time step ``dt`` (``leg_steps``)."""
        return leg_steps(self.resolved_legs(), dt)

    def resolved_legs(self) -> list[StrainLeg]:
        """The strain path as legs."""
        if self.legs is not None:
            return list(self.legs)
        strain = self.strain if self.strain is not None else DEFAULT_STRAIN[self.test]
        duration = self.duration if self.duration is not None else DEFAULT_DURATION[self.test]
        if self.test == "isotropic":
            return [StrainLeg(d_eps_xx=strain, d_eps_yy=strain, duration=duration)]
        return [StrainLeg(d_eps_xx=strain, d_eps_yy=-strain, duration=duration)]


def leg_steps(legs: list[StrainLeg], dt: float) -> list[int]:
    """Whole steps of each leg at time step ``dt`` [s]: durations are rounded
    to whole steps, at least one (the schedule the simulation runs)."""
    return [max(1, int(round(leg.duration / dt))) for leg in legs]
