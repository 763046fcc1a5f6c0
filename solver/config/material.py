"""Particles, contact law, numerics and the preparation (docs/physics.md
sections 1-4.2): ``Material``, ``Numerics``, ``PrepareConfig`` and the defaults
derived from them (contact time, time step, box mass)."""
from __future__ import annotations

import math
import typing
from typing import Optional

from pydantic import BaseModel, ConfigDict, Field, model_validator

from ..errors import ConfigError

__all__ = ["Material", "Numerics", "PrepareConfig", "contact_time", "default_time_step", "default_box_mass",
           "FRICTION_FIELDS", "numeric_type", "P0_OVER_K_MIN", "check_p0",
           "BOX_MASS_REFERENCE_N", "MAX_PARTICLES"]


def _merged(base: dict, changes: dict) -> dict:
    """``base`` with ``changes`` applied, nested dicts merged key by key."""
    out = dict(base)
    for key, value in changes.items():
        out[key] = _merged(out[key], value) if isinstance(value, dict) and isinstance(out.get(key), dict) else value
    return out


class _Frozen(BaseModel):
    """Frozen config models, unknown fields refused; a nested model given as
    a mapping means "that field's default with these fields changed", at
    every level (``{"isotropic": {"duration": 0.5}}`` keeps the isotropic
    test's name and its 5 snapshots)."""

    model_config = ConfigDict(frozen=True, extra="forbid")

    @model_validator(mode="before")
    @classmethod
    def _partial_nested(cls, data):
        if not isinstance(data, dict):
            return data
        out = None
        for name, info in cls.model_fields.items():
            value = data.get(name)
            if not isinstance(value, dict):
                continue
            default = info.get_default(call_default_factory=True)
            if not isinstance(default, BaseModel):
                continue
            if out is None:
                out = dict(data)
            # the default's own values fill what the mapping leaves out
            out[name] = _merged(default.model_dump(), value)
        return data if out is None else out


def numeric_type(annotation):
    """int or float for an int/float field annotation, also an Optional one; else None."""
    if annotation in (int, float):
        return annotation
    args = [a for a in typing.get_args(annotation) if a is not type(None)]
    return args[0] if len(args) == 1 and args[0] in (int, float) else None


class Material(_Frozen):
    """Particles and the normal contact law (docs/physics.md sections 1-3, eq. (5))."""

    k: float = Field(1.0e4, gt=0, le=1e12, description="normal contact stiffness k [N/m]")
    gamma_p: float = Field(0.2938, ge=0, le=1e6, description="normal (inter-particle) contact damping gamma_p [N s/m]")
    gamma_b: float = Field(0.0294, ge=0, le=1e6, description="background damping gamma_b on the velocity relative to the affine flow [N s/m]")
    rho: float = Field(20.0, ge=1e-6, le=1e8, description="2D particle density [kg/m^2]; m_p = rho pi r_p^2")
    r_min: float = Field(3.7e-3, ge=1e-7, le=10.0, description="smallest radius [m] (uniform radius distribution)")
    r_max: float = Field(7.4e-3, ge=1e-7, le=10.0, description="largest radius [m] (uniform radius distribution)")
    clip_attractive: bool = Field(False, description="clip the total normal force at zero (eq. 5 lets the dashpot pull; off by default)")
    mu: float = Field(0.0, ge=0, le=10.0, description="Coulomb friction coefficient mu [-]: |f_t| <= mu f_n; 0 = frictionless disks (the paper)")
    k_t: Optional[float] = Field(
        None, gt=0, le=1e12,
        description="tangential contact stiffness k_t [N/m] (Cundall-Strack spring); default 2/7 k")
    gamma_t: Optional[float] = Field(
        None, ge=0, le=1e6,
        description="tangential contact damping gamma_t [N s/m] on the tangential relative velocity; default gamma_p/4 (Luding's ratio)")
    gamma_r: Optional[float] = Field(
        None, ge=0, le=1e6,
        description="rotational background damping gamma_r [N s/m]: torque -gamma_r r_p^2 omega_p; default gamma_b/2, "
                    "so that rotation relaxes at the translational rate gamma_b/m_p")

    @model_validator(mode="after")
    def _physics(self):
        if self.r_min > self.r_max:
            raise ValueError(f"material.r_min ({self.r_min} m) must be <= material.r_max ({self.r_max} m)")
        m_r = 0.5 * self.rho * math.pi * self.r_min**2  # > 0: rho and r_min have lower bounds
        if self.k / m_r <= (self.gamma_p / (2.0 * m_r)) ** 2:
            raise ValueError(
                "material.gamma_p: the smallest contact is overdamped "
                f"(gamma_p must be < 2 sqrt(k m_r) = {2.0 * math.sqrt(self.k * m_r):.4g} N s/m)"
            )
        return self

    @property
    def frictional(self) -> bool:
        """True when contacts carry tangential forces (mu > 0)."""
        return self.mu > 0.0

    @property
    def k_tangential(self) -> float:
        """k_t in force [N/m]: the field, or 2/7 k (the ratio of LAMMPS'
        examples and Luding's papers; for disks it puts the tangential
        contact frequency, sqrt(3 k_t/m_r), just below the normal one)."""
        return self.k_t if self.k_t is not None else 2.0 / 7.0 * self.k

    @property
    def gamma_tangential(self) -> float:
        """gamma_t in force [N s/m]: the field, or gamma_p/4."""
        return self.gamma_t if self.gamma_t is not None else 0.25 * self.gamma_p

    @property
    def gamma_rotational(self) -> float:
        """gamma_r in force [N s/m]: the field, or gamma_b/2 (with I = m r^2/2
        the rotational relaxation rate 2 gamma_r/m then equals gamma_b/m)."""
        return self.gamma_r if self.gamma_r is not None else 0.5 * self.gamma_b

    @property
    def m_min(self) -> float:
        """Mass of the smallest particle [kg]."""
        return self.rho * math.pi * self.r_min**2

    @property
    def d_mean(self) -> float:
        """Mean diameter of the radius distribution [m]."""
        return self.r_min + self.r_max


#: The fields of the tangential contact law (Coulomb friction, the
#: Cundall-Strack spring, rotational damping): what a test may change on a
#: packing prepared with another friction.
FRICTION_FIELDS = ("mu", "k_t", "gamma_t", "gamma_r")


def contact_time(material: Material) -> float:
    """Half period t_c of the smallest pair [s] (eq. 6).

    t_c = pi / sqrt(k/m_r - (gamma_p/(2 m_r))^2), m_r = m_min/2.
    """
    m_r = 0.5 * material.m_min
    return math.pi / math.sqrt(material.k / m_r - (material.gamma_p / (2.0 * m_r)) ** 2)


def default_time_step(material: Material, divisor: float = 50.0) -> float:
    """dt = t_c / divisor [s]; the paper's eq. 6 uses divisor 50."""
    return contact_time(material) / divisor


#: Largest packing the preparation accepts: about a million disks fit one machine's memory
#: (docs/performance.md, "A million disks").
MAX_PARTICLES = 2_000_000

#: The packing size from which the default box mass stops growing with N.
BOX_MASS_REFERENCE_N = 1000


def default_box_mass(total_particle_mass: float, n_particles: int) -> float:
    """Default box mass m_L [kg]: 1e-3 of the total particle mass, at most
    that of ``BOX_MASS_REFERENCE_N`` = 1000 disks (above 1000 disks: the
    mean particle mass, 1e-3 * total * 1000 / N).

    The paper gives none.  Divided by L, eqs. 7-8 are the box's strain
    equation m_L eps'' = -gamma_L eps' + (sigma_aa - p_a) L_other / L
    (eps' = L'/L; sigma - p_a ~ B eps with the 2D bulk modulus B ~ 1e3-1e4
    N/m): every coefficient is intensive except m_L.  Up to 1000 disks
    m_L <= 2e-3 kg keeps the box overdamped (gamma_L^2 > 4 m_L K_box with
    gamma_L = 10 N s/m and K_box ~ 2B ~ 1e4 N/m): it relaxes in
    gamma_L / K_box, independent of N, settles at p0 without oscillating and
    without ramming the jammed packing, and its inertia time m_L / gamma_L
    is a few steps.  A box mass growing with N beyond that (1e-3 of any
    packing's mass, the former default) makes the box's damping ratio
    gamma_L / (2 sqrt(m_L B)) fall as 1/sqrt(N) and its ring-down time
    2 m_L / gamma_L grow as N (6 s at 1e6 disks, m_L = 32 kg): measured, the
    preparation of 64,000 disks took 1.8x the steps of 1000 (119,000 against
    67,500).  Up to 1000 disks the box mass is the former default to the bit.
    """
    if n_particles < 1:
        raise ValueError(f"n_particles = {n_particles} must be >= 1")
    return 1e-3 * total_particle_mass * min(1.0, BOX_MASS_REFERENCE_N / n_particles)


class Numerics(_Frozen):
    """Integration and neighbour-search settings."""

    dt: Optional[float] = Field(None, ge=1e-12, description="time step [s]; default t_c/dt_divisor (eq. 6). Must be <= t_c/10")
    dt_divisor: float = Field(50.0, ge=10.0, le=1e6, description="t_c/dt when dt is not given (eq. 6: 50)")
    skin: float = Field(0.2, gt=0, le=2.0, description="Verlet-list skin as a fraction of the mean diameter (LAMMPS-style, 0.2)")
    max_overlap: float = Field(
        0.5, gt=0, le=1.0,
        description="blow-up threshold: largest overlap / mean radius of the pair, 2 delta/(r_i + r_j); the "
                    "equilibrium at p0/k = 0.1 (p0 = 1000 N/m with Table 1) holds overlaps up to 0.36",
    )
    chunk_steps: int = Field(5000, ge=1, le=10**8, description="steps per compiled call (GIL released for a whole chunk)")

    def time_step(self, material: Material) -> float:
        """The time step in force for this material [s]."""
        return self.dt if self.dt is not None else default_time_step(material, self.dt_divisor)

    def check(self, material: Material) -> None:
        """Cross-check against the material: dt within the stability margin
        (with friction also of the tangential oscillation of the smallest
        pair, angular frequency sqrt(3 k_t / m_r) for disks: the tangential
        effective mass of two disks with I = m r^2/2 is m_r/3)."""
        t_c = contact_time(material)
        if material.frictional:
            t_c = min(t_c, math.pi / math.sqrt(3.0 * material.k_tangential / (0.5 * material.m_min)))
        if self.time_step(material) > t_c / 10.0:
            raise ConfigError(
                f"numerics.dt = {self.time_step(material):.4g} s is above the stability limit: allowed range "
                f"(0, {t_c / 10.0:.4g}] s, i.e. at most t_c/10 with t_c = {t_c:.4g} s (eq. 6)"
            )


#: Lowest accepted p0/k, two decades below the lowest pressure at which the preparation was
#: measured to converge (p0/k = 1e-4, PrepareConfig): the gas closes at most at the rate
#: p0/gamma_L, so below this the preparation only runs on to max_time and fails.
P0_OVER_K_MIN = 1e-6


def check_p0(p0: float, material: "Material") -> None:
    """ValueError naming ``p0`` when p0/k is below ``P0_OVER_K_MIN``."""
    if p0 < P0_OVER_K_MIN * material.k:
        raise ValueError(f"p0 = {p0:g} N/m is below {P0_OVER_K_MIN:g} k = {P0_OVER_K_MIN * material.k:g} N/m "
                         f"(k = {material.k:g} N/m): so low a pressure cannot be prepared before max_time; "
                         "raise p0 or lower k")


class PrepareConfig(_Frozen):
    """Preparation of an isotropic packing at pressure p0 (docs/physics.md section 4.2).

    A random, overlap-free gas at ``gas_packing_fraction`` is compressed by the
    stress-controlled box of eqs. 7-8, its rate |Ldot|/L capped at
    ``max_strain_rate`` (works from p0 = 1 to 1000 N/m, p0/k = 1e-4 to 0.1:
    measured for 1000 disks 1.4e6 steps, 34 s at p0 = 1 N/m, where the gas
    closes at p0/gamma_L = 0.1/s; 3-5e4 steps, about 1 s from 100 to
    1000 N/m), until (all three hold, checked every
    ``check_every`` steps after at least one box relaxation time):
    |sigma_xx - p0| and |sigma_yy - p0| <= pressure_rtol p0, and the kinetic
    energy <= kinetic_rtol times the elastic energy.  Since each axis is
    controlled separately, isotropy follows from the pressure tolerance:
    |sigma_xx - sigma_yy| <= 2 pressure_rtol p0.
    """

    n_particles: int = Field(
        1000, ge=2, le=MAX_PARTICLES,
        description="number of disks N (the preparation needs about 0.8 kB of memory per disk: 796 MB measured for 1e6)",
    )
    seed: int = Field(0, ge=0, le=2**63 - 1, description="seed of the radii, positions and velocities")
    p0: float = Field(100.0, gt=0, le=1e9, description="target pressure p0 [N/m]")
    gamma_L: float = Field(10.0, ge=0, le=1e9, description="box damping gamma_L [N s/m] (eqs. 7-8)")
    box_mass: Optional[float] = Field(
        None, gt=0, le=1e9,
        description="box mass m_L [kg]; default 1e-3 of the total particle mass, at most that of 1000 such disks "
                    "(``default_box_mass``; the paper gives none)",
    )
    max_strain_rate: float = Field(
        5.0, ge=0, le=1e6,
        description="largest compression rate |Ldot|/L of the box [1/s]; 0: uncapped.  Without a cap the gas "
                    "collapses at its terminal rate p0/gamma_L (100/s at p0 = 1000 N/m) faster than the "
                    "contacts push back; 5/s prepared every tried seed from p0 = 1 to 1000 N/m",
    )
    gas_packing_fraction: float = Field(0.3, gt=0.01, le=0.5, description="packing fraction of the initial random gas")
    initial_speed: float = Field(0.0, ge=0, le=100.0, description="rms speed of the initial gas velocities [m/s]")
    pressure_rtol: float = Field(1e-3, gt=0, le=0.5, description="tolerance on |sigma_aa - p0|/p0 for each axis")
    kinetic_rtol: float = Field(1e-6, gt=0, le=1.0, description="tolerance on kinetic energy / elastic energy")
    check_every: int = Field(500, ge=1, le=10**7, description="steps between convergence checks")
    max_time: float = Field(30.0, gt=0, le=1e4, description="simulated time [s] after which the preparation fails")
    dt_divisor: Optional[float] = Field(
        None, ge=10.0, le=1e6,
        description="t_c/dt of the preparation only; default: the time step of numerics (t_c/50), which the "
                    "packing keeps for the tests that follow.  10, the largest step numerics allows, prepares in "
                    "about a fifth of the steps (1000 disks: 10,000-13,000 against 46,000-66,000; 64,000: 17,500 "
                    "against 92,000) other packings at the same p0",
    )
    material: Material = Field(default_factory=Material)
    numerics: Numerics = Field(default_factory=Numerics)

    @model_validator(mode="after")
    def _pressure_above_floor(self):
        check_p0(self.p0, self.material)
        return self

    def estimated_time(self) -> float:
        """Simulated time the preparation is expected to take [s], at most ``max_time``.

        The gas is compressed from ``gas_packing_fraction`` to jamming
        (phi_J ~ 0.85 for polydisperse disks): a volumetric strain of
        ln(phi_J / phi_gas), at the box's rate, which is at most
        ``max_strain_rate`` and at most the terminal rate p0/gamma_L of the
        damped box; times 2 for the settling at p0.  This bounds the
        measured preparations (1000 disks: 1.4e6 steps at p0 = 1 N/m, where
        p0/gamma_L = 0.1/s; 3-5e4 steps from 100 to 1000 N/m).
        """
        rates = [self.p0 / self.gamma_L] if self.gamma_L > 0 else []
        if self.max_strain_rate > 0:
            rates.append(self.max_strain_rate)
        if not rates:
            return self.max_time
        strain = math.log(0.85 / self.gas_packing_fraction)
        return min(self.max_time, 2.0 * strain / min(rates))

    def preparation_numerics(self) -> "Numerics":
        """The numerics the preparation steps with: ``numerics``, its time step
        t_c/``dt_divisor`` where that is given."""
        if self.dt_divisor is None:
            return self.numerics
        return self.numerics.model_copy(update={"dt": None, "dt_divisor": self.dt_divisor})

    def model_post_init(self, __context) -> None:
        self.numerics.check(self.material)
        if self.dt_divisor is not None:
            try:
                self.preparation_numerics().check(self.material)
            except ConfigError as exc:
                raise ConfigError(f"prepare.dt_divisor = {self.dt_divisor:g} is too small for this material: {exc}; "
                                  "raise prepare.dt_divisor") from None
