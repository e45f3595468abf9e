"""The actuator's mass, part by part, and its torque density (the paper's Table I: 35.72 Nm/kg).

The paper gives the torque density but no masses. The model's mass has two kinds of parts:

- **Catalogue parts** (motors, harmonic drive unit): the maker's mass as recorded in
  ``docs/catalogue.md``, each with its source and reliability tag (``[C]`` maker's document,
  ``[T]`` third party quoting the maker, ``[M]`` from memory, ``[E]`` estimated with the method
  stated).
- **Structure and small parts** (leaves, leaf hub, roller carrier, housing, flanges, ball screw,
  bearings, encoders, fasteners): from the configuration's geometry where it has one (the leaves'
  volume from their profile, the screw from the roller travel) and otherwise from the dimensions
  in :class:`Structure`, which are design assumptions (``docs/prototype.md`` section "Masses"),
  times the material's density.

Every part carries a low and a high estimate beside its value, so the torque density comes with
the range the uncertain parts allow. SI units: kg, m, kg/m^3, Nm/kg.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields

from ._core import ActuatorConfig

__all__ = ["DENSITY", "Part", "Structure", "mass_model", "torque_density", "total_mass"]

DENSITY = {
    # Sources in detail: docs/catalogue.md sections 6 (spring steel) and 5 (steel); the strings are
    # what the report shows, so they name the source themselves.
    "spring steel": (7850.0, "51CrV4 (1.8159), EN 10083-3 data sheet: 7.85 t/m^3 [C]"),
    "bearing steel": (7810.0, "100Cr6 (1.3505): 7.81 t/m^3 [M]"),
    "steel": (7850.0, "carbon steel, 7.85 t/m^3 (the FANUC servo manual's 7.8 t/m^3 for screws)"),
    "aluminium": (2700.0, "6061-T6: 2.70 t/m^3 [M]"),
    "FR-4": (1850.0, "glass-epoxy circuit board: 1.85 t/m^3 [M]"),
}
"""Density of each material, kg/m^3, with its source."""


@dataclass(frozen=True)
class Part:
    """One line of the mass model."""

    name: str
    group: str
    """``"catalogue"`` (a maker's mass) or ``"structure"`` (from geometry and density)."""
    count: int
    unit_mass: float
    """kg per piece (the best estimate)."""
    low: float
    """kg per piece, lowest plausible."""
    high: float
    """kg per piece, highest plausible."""
    source: str
    """Where the value comes from (catalogue, with its tag, or the geometry and material)."""

    @property
    def mass(self) -> float:
        """``count * unit_mass``, kg."""
        return self.count * self.unit_mass


@dataclass(frozen=True)
class Structure:
    """Dimensions of the parts the paper does not describe (m): design assumptions that fit the
    configuration (the VSAM inside the EC 90 flat's 90 mm envelope, Fig. 1), and the fraction of
    each part's envelope that is material (pockets, slots, holes)."""

    housing_outer_diameter: float = 0.094
    """Aluminium tube around the VSAM: 2 mm clear of the EC 90 flat's 90 mm."""
    housing_wall: float = 0.002
    housing_extra_length: float = 0.030
    """Beyond the leaf length: the leaf clamp (15 mm) and the roller carrier's overhang (15 mm)."""
    end_plate_thickness: float = 0.005
    """Two aluminium end plates of the housing's diameter."""
    end_plate_fill: float = 0.7
    hub_diameter: float = 0.080
    """Aluminium hub clamping the eight leaves at radius ``vsam.lever_radius``."""
    hub_thickness: float = 0.012
    hub_fill: float = 0.8
    carrier_outer_diameter: float = 0.080
    """Aluminium ring (the mobile frame, Fig. 2a) holding the 16 rollers."""
    carrier_inner_diameter: float = 0.060
    carrier_length: float = 0.015
    roller_pin_diameter: float = 0.003
    """Steel axle of each roller."""
    roller_pin_length: float = 0.012
    link_flange_diameter: float = 0.060
    """Aluminium output flange."""
    link_flange_thickness: float = 0.008
    adapter_diameter: float = 0.100
    """Aluminium plate joining motor 1 + harmonic drive to the VSAM housing."""
    adapter_thickness: float = 0.006
    adapter_fill: float = 0.7
    screw_extra_length: float = 0.085
    """Ball-screw shaft beyond the roller travel: the nut (35 mm), the support bearings and the
    coupling to motor 2 (50 mm); with the 65 mm travel the prototype's 0.15 m screw."""
    fasteners: float = 0.05
    """Screws and pins, as a fraction of the structure's mass (low 0.02, high 0.10)."""


def _disk(d: float, t: float) -> float:
    return math.pi / 4 * d * d * t


def _ring(do: float, di: float, t: float) -> float:
    return math.pi / 4 * (do * do - di * di) * t


def _bearing(do: float, di: float, width: float) -> float:
    """A deep-groove ball bearing's mass from its ISO 15 envelope: 60 % of the annulus is steel
    (rings and balls; checked against SKF's listed 6000, 19 g [M]: this gives 17.7 g)."""
    return 0.6 * _ring(do, di, width) * DENSITY["bearing steel"][0]


def mass_model(config: ActuatorConfig | None = None, structure: Structure | None = None) -> list[Part]:
    """The actuator's parts with their masses (kg). ``config``: the configuration (its leaves,
    roller travel and ball screw set the leaves' and the screw's mass); ``structure``: the
    dimensions of the rest (:class:`Structure`). The motor drivers (ESCON 50/5) and cables are
    not part of the actuator (the paper's Table I counts the actuator)."""
    cfg = config if config is not None else ActuatorConfig.paper_prototype()
    s = structure if structure is not None else Structure()
    steel, alu = DENSITY["steel"][0], DENSITY["aluminium"][0]
    # Sources in detail: docs/catalogue.md sections 1 (motor 1), 4 (harmonic drive), 2 (motor 2).
    parts = [
        Part(
            "motor 1: maxon EC 90 flat 90 W, 48 V (244879)",
            "catalogue",
            1,
            0.648,
            0.600,
            0.648,
            "648 g, maxon catalogue sheet quoted by a public repository [T]; another third-party list gives ~600 g",
        ),
        Part(
            "harmonic drive: CSG-20-100-2UH unit (with its output cross-roller bearing)",
            "catalogue",
            1,
            0.98,
            0.98,
            0.98,
            "0.98 kg, Harmonic Drive CSG-2UH product page quoted by two public repositories [T]",
        ),
        Part(
            "motor 2: maxon EC 60 flat 150 W, 24 V (625858)",
            "catalogue",
            1,
            0.350,
            0.350,
            0.470,
            "350 g, maxon sheet reproduced in R. Klein (2023), FAU master's thesis, Appendix B [T]; high: the 100 W "
            "version's ~470 g [M]",
        ),
    ]
    # The leaves: volume from their profile (uniform or not), spring steel.
    rho_leaf, src_leaf = DENSITY["spring steel"]
    leaf = cfg.leaf_volume * rho_leaf
    parts.append(
        Part(
            f"leaf springs ({cfg.leaf_profile['kind']} profile)",
            "structure",
            int(cfg["leaf.count"]),
            leaf,
            leaf,
            leaf,
            f"the configuration's leaf volume {1e6 * cfg.leaf_volume:.3f} cm^3 x {src_leaf}",
        )
    )
    travel = cfg["rollers.max"] - cfg["rollers.min"]
    screw_len = travel + s.screw_extra_length
    d_nom, d_root = 0.012, 0.0099  # SFU1204: 12 mm nominal, ~9.9 mm root (docs/catalogue.md section 5)
    screw = _disk(0.5 * (d_nom + d_root), screw_len) * steel
    parts.append(
        Part(
            "ball-screw shaft, 12 x 4 mm (SFU1204 class)",
            "structure",
            1,
            screw,
            _disk(d_root, screw_len) * steel,
            _disk(d_nom, screw_len) * steel,
            f"steel cylinder {1e3 * screw_len:.0f} mm long (roller travel + nut, supports and coupling), mean of the "
            "12 mm nominal and ~9.9 mm root diameters (low: root, high: nominal) [E]",
        )
    )
    # Nut: a 24 mm body 40 mm long with a 40 x 10 mm flange, bored 12 mm, 85 % material [M dimensions].
    nut = 0.85 * (_ring(0.024, 0.012, 0.040) + _ring(0.040, 0.024, 0.010)) * steel
    parts.append(
        Part(
            "ball nut, flanged (SFU1204 class)",
            "structure",
            1,
            nut,
            0.7 * nut,
            1.2 * nut,
            "steel: 24 mm body 40 mm long with a 40 x 10 mm flange, bored 12 mm, 85 % material (DIN 69051-style "
            "dimensions from memory [M]) [E]",
        )
    )
    parts += [
        Part(
            "ball-screw support bearings, 6000 (10 x 26 x 8 mm)",
            "structure",
            2,
            _bearing(0.026, 0.010, 0.008),
            _bearing(0.026, 0.010, 0.008),
            0.019,
            "ISO 15 envelope, 60 % bearing steel [E]; high: SKF's listed 19 g [M]",
        ),
        Part(
            "roller bearings, 623 (3 x 10 x 4 mm), two per leaf",
            "structure",
            2 * int(cfg["leaf.count"]),
            _bearing(0.010, 0.003, 0.004),
            _bearing(0.010, 0.003, 0.004),
            0.0017,
            "ISO 15 envelope, 60 % bearing steel [E]; high 1.7 g [M] (Fig. 2: two rollers per leaf)",
        ),
        Part(
            "link bearing, thin section 61808 (40 x 52 x 7 mm)",
            "structure",
            1,
            _bearing(0.052, 0.040, 0.007),
            _bearing(0.052, 0.040, 0.007),
            0.032,
            "between the gear output and the link (they turn relative to each other by the deflection); ISO 15 "
            "envelope [E]; high 32 g [M]",
        ),
    ]
    # Encoders: the paper's 1000 ppr on the motors (maxon MILE for EC flat motors exists,
    # docs/catalogue.md section 7; its mass was not found) and a 10000 ppr link encoder.
    fr4 = DENSITY["FR-4"][0]
    mile90 = 1.5 * _ring(0.090, 0.040, 0.0016) * fr4
    mile60 = 1.5 * _ring(0.060, 0.025, 0.0016) * fr4
    parts += [
        Part(
            "motor-1 encoder, 1000 ppr (MILE for EC 90 flat)",
            "structure",
            1,
            mile90,
            mile90,
            0.05,
            "a 1.6 mm FR-4 ring of the motor's 90 mm diameter, x1.5 for parts and cover [E]; no catalogue mass found",
        ),
        Part(
            "motor-2 encoder, 1000 ppr (MILE for EC 60 flat)",
            "structure",
            1,
            mile60,
            mile60,
            0.04,
            "a 1.6 mm FR-4 ring of the motor's 60 mm diameter, x1.5 [E]; no catalogue mass found",
        ),
        Part(
            "link encoder, 10000 ppr (hollow-shaft optical kit)",
            "structure",
            1,
            0.06,
            0.03,
            0.15,
            "code disk, read head and housing: 60 g, range 30 - 150 g [E] (the paper names only its resolution)",
        ),
    ]
    housing_len = cfg["leaf.length"] + s.housing_extra_length
    do = s.housing_outer_diameter

    def machined(name: str, count: int, unit: float, how: str) -> Part:
        # +-20 %: the dimensions are assumptions, not drawings.
        return Part(
            name, "structure", count, unit, 0.8 * unit, 1.2 * unit, how + "; aluminium 2.70 t/m^3, steel 7.85 t/m^3; +-20 % [E]"
        )

    n_rollers = 2 * int(cfg["leaf.count"])
    structure_parts = [
        machined(
            "housing tube, aluminium",
            1,
            _ring(do, do - 2 * s.housing_wall, housing_len) * alu,
            f"{1e3 * do:.0f} mm x {1e3 * s.housing_wall:.0f} mm wall x {1e3 * housing_len:.0f} mm (leaf length + "
            f"{1e3 * s.housing_extra_length:.0f} mm)",
        ),
        machined(
            "housing end plates, aluminium",
            2,
            s.end_plate_fill * _disk(do, s.end_plate_thickness) * alu,
            f"{1e3 * do:.0f} x {1e3 * s.end_plate_thickness:.0f} mm, {100 * s.end_plate_fill:.0f} % material",
        ),
        machined(
            "leaf hub (clamp), aluminium",
            1,
            s.hub_fill * _disk(s.hub_diameter, s.hub_thickness) * alu,
            f"{1e3 * s.hub_diameter:.0f} x {1e3 * s.hub_thickness:.0f} mm, {100 * s.hub_fill:.0f} % material "
            f"(the leaves at r = {1e3 * cfg['vsam.lever_radius']:.0f} mm)",
        ),
        machined(
            "roller carrier (mobile frame), aluminium",
            1,
            _ring(s.carrier_outer_diameter, s.carrier_inner_diameter, s.carrier_length) * alu,
            f"ring {1e3 * s.carrier_outer_diameter:.0f} / {1e3 * s.carrier_inner_diameter:.0f} x {1e3 * s.carrier_length:.0f} mm",
        ),
        machined(
            "roller axles, steel",
            n_rollers,
            _disk(s.roller_pin_diameter, s.roller_pin_length) * steel,
            f"{1e3 * s.roller_pin_diameter:.0f} x {1e3 * s.roller_pin_length:.0f} mm pins",
        ),
        machined(
            "link flange, aluminium",
            1,
            _disk(s.link_flange_diameter, s.link_flange_thickness) * alu,
            f"{1e3 * s.link_flange_diameter:.0f} x {1e3 * s.link_flange_thickness:.0f} mm",
        ),
        machined(
            "motor-1 / gear adapter plate, aluminium",
            1,
            s.adapter_fill * _disk(s.adapter_diameter, s.adapter_thickness) * alu,
            f"{1e3 * s.adapter_diameter:.0f} x {1e3 * s.adapter_thickness:.0f} mm, {100 * s.adapter_fill:.0f} % material",
        ),
    ]
    parts += structure_parts
    machined = sum(p.mass for p in structure_parts)
    parts.append(
        Part(
            "fasteners (screws, pins)",
            "structure",
            1,
            s.fasteners * machined,
            0.02 * machined,
            0.10 * machined,
            f"{100 * s.fasteners:.0f} % of the machined structure (2 - 10 %) [E]",
        )
    )
    return parts


def total_mass(parts: list[Part]) -> tuple[float, float, float]:
    """``(mass, low, high)`` of the parts, kg."""
    return (
        sum(p.mass for p in parts),
        sum(p.count * p.low for p in parts),
        sum(p.count * p.high for p in parts),
    )


def torque_density(config: ActuatorConfig | None = None, parts: list[Part] | None = None) -> dict:
    """Torque density, Nm/kg: the peak output torque of motor 1 through the gear
    (``ActuatorConfig.peak_output_torque``, the paper's "~100 Nm", Sec. II.A) over the total mass,
    with the range of the mass's low and high estimates. Also the spring-limited figure: the
    largest torque the springs carry within their safe deflection (the stiff end, where the leaves
    reach yield first) over the same mass. Keys: ``value``, ``low``, ``high`` (Nm/kg),
    ``torque`` (Nm), ``mass``, ``mass_low``, ``mass_high`` (kg), ``spring_torque`` (Nm),
    ``spring_value`` (Nm/kg)."""
    from .mechanics import Vsam

    cfg = config if config is not None else ActuatorConfig.paper_prototype()
    ps = parts if parts is not None else mass_model(cfg)
    m, lo, hi = total_mass(ps)
    tau = cfg.peak_output_torque
    v = Vsam(cfg)
    x_stiff = cfg["rollers.min"]
    spring = abs(float(v.ldm(x_stiff, float(v.safe_deflection(x_stiff))).torque))
    return {
        "value": tau / m,
        "low": tau / hi,
        "high": tau / lo,
        "torque": tau,
        "mass": m,
        "mass_low": lo,
        "mass_high": hi,
        "spring_torque": spring,
        "spring_value": spring / m,
    }


PART_UNITS = {f.name: ("kg" if f.name in ("unit_mass", "low", "high") else "") for f in fields(Part)}
"""Units of the :class:`Part` columns."""
