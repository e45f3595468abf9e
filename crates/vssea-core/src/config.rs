//! Every physical parameter of the actuator, in SI units and radians, validated once.
//!
//! One schema, owned here: the TOML file format, the Python `vssea.ActuatorConfig` and the
//! validation all come from these structs, so they cannot disagree. [`ActuatorConfig::paper_prototype`]
//! is the documented default; `docs/prototype.md` gives the source or derivation of each value.

use crate::error::ConfigError;
use crate::mechanism::profile::LeafProfile;

/// The leaf springs of the VSAM (all identical, radially distributed, clamped at one end).
#[derive(Clone, Copy, Debug, PartialEq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
#[cfg_attr(feature = "serde", serde(deny_unknown_fields))]
pub struct LeafSprings {
    /// Number of leaves (the paper's prototype has 8).
    pub count: u32,
    /// Free length from the clamp to the free end, m.
    pub length: f64,
    /// Width (the stiff, radial direction), m.
    pub width: f64,
    /// Thickness (the bending, tangential direction), m.
    pub thickness: f64,
    /// Young's modulus, Pa.
    pub youngs_modulus: f64,
    /// Yield strength (0.2 % proof stress), Pa.
    pub yield_strength: f64,
    /// Shape along the length (`[leaf.profile]` in TOML; `docs/mechanics.md` section 7).
    /// Uniform by default: an absent section means the uniform leaf described by the fields
    /// above (so every file written before profiles existed reads unchanged), and a uniform
    /// profile is not written (so its TOML, and every map header, is as before).
    #[cfg_attr(
        feature = "serde",
        serde(default, skip_serializing_if = "LeafProfile::is_uniform")
    )]
    pub profile: LeafProfile,
}

/// Geometry and passive behaviour of the variable stiffness mechanism.
#[derive(Clone, Copy, Debug, PartialEq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
#[cfg_attr(feature = "serde", serde(deny_unknown_fields))]
pub struct Vsam {
    /// Lever radius `r`: distance of the roller contact from the actuator axis, m.
    pub lever_radius: f64,
    /// Deflection hard stop `|q_l - q_g|`, rad (the paper's +-25 degrees).
    pub deflection_limit: f64,
    /// Viscous damping between gear and link (rollers, leaves), Nm s/rad (`docs/prototype.md`).
    pub relative_damping: f64,
    /// Coulomb friction torque between gear and link, Nm.
    pub relative_friction: f64,
}

/// Roller travel: axial roller position `x_r` measured from the leaf clamp, m.
#[derive(Clone, Copy, Debug, PartialEq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
#[cfg_attr(feature = "serde", serde(deny_unknown_fields))]
pub struct Rollers {
    /// End stop nearest the clamp (stiffest setting), m.
    pub min: f64,
    /// End stop nearest the free end (softest setting), m.
    pub max: f64,
}

/// The ball screw that moves the rollers: `x_r = eta q_m2`, `eta = lead / (2 pi)`.
#[derive(Clone, Copy, Debug, PartialEq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
#[cfg_attr(feature = "serde", serde(deny_unknown_fields))]
pub struct BallScrew {
    /// Lead (axial travel per revolution), m.
    pub lead: f64,
    /// Efficiency when the motor drives the load (rotation to translation), 0..1.
    pub efficiency: f64,
    /// Efficiency when the load back-drives the motor (translation to rotation), 0..1;
    /// 0 means the screw is self-locking.
    pub backdrive_efficiency: f64,
}

/// A motor with its current driver (ESCON 50/5 in the paper).
#[derive(Clone, Copy, Debug, PartialEq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
#[cfg_attr(feature = "serde", serde(deny_unknown_fields))]
pub struct Motor {
    /// Rotor inertia (plus anything rigidly attached on the motor side), kg m^2.
    pub inertia: f64,
    /// Viscous friction on the motor shaft, Nm s/rad.
    pub viscous: f64,
    /// Coulomb friction on the motor shaft, Nm.
    pub coulomb: f64,
    /// Torque constant, Nm/A.
    pub torque_constant: f64,
    /// Terminal resistance (phase to phase), Ohm: copper loss `R i^2` in the electrical energy.
    pub resistance: f64,
    /// Driver continuous current limit, A.
    pub current_continuous: f64,
    /// Driver peak current limit, A.
    pub current_peak: f64,
    /// Maximum motor speed, rad/s.
    pub max_speed: f64,
    /// Speed constant `k_n` of the winding, rad/(V s) (catalogues give rpm/V): the back-EMF is
    /// `w / k_n`, V.
    pub speed_constant: f64,
    /// Supply voltage `+V_CC` of the driver, V.
    pub supply_voltage: f64,
    /// Largest output voltage of the driver as a fraction of its supply, 0..1 (ESCON 50/5:
    /// 0.98): the terminal voltage is at most `output_voltage_ratio * supply_voltage`.
    pub output_voltage_ratio: f64,
    /// Bandwidth of the driver's current loop, modelled as a first-order lag, Hz.
    pub current_bandwidth: f64,
}

/// The gearbox of motor 1 (a harmonic drive in the paper).
#[derive(Clone, Copy, Debug, PartialEq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
#[cfg_attr(feature = "serde", serde(deny_unknown_fields))]
pub struct Gear {
    /// Reduction ratio `N` (`q_g = q_m1 / N`).
    pub ratio: f64,
    /// Gearbox inertia `J_g`, referred to the gearbox output, kg m^2 (Eq. 1 divides by N^2).
    pub inertia: f64,
    /// Gearbox viscous friction `b_g`, referred to the output, Nm s/rad.
    pub viscous: f64,
    /// Efficiency when motor 1 drives the output, 0..1: the dynamics lose `1/efficiency - 1`
    /// of the transmitted torque as friction (`docs/dynamics.md`), and it enters the peak
    /// output torque figure.
    pub efficiency: f64,
    /// Efficiency when the output back-drives motor 1, 0..1 (0: self-locking): the dynamics
    /// lose `1 - backdrive_efficiency` of the transmitted torque.
    pub backdrive_efficiency: f64,
}

/// The output link.
#[derive(Clone, Copy, Debug, PartialEq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
#[cfg_attr(feature = "serde", serde(deny_unknown_fields))]
pub struct Link {
    /// Link inertia `J_l` about the actuator axis, kg m^2.
    pub inertia: f64,
    /// Link viscous friction `b_l` (absolute speed), Nm s/rad.
    pub viscous: f64,
    /// Link Coulomb friction, Nm.
    pub coulomb: f64,
}

/// Encoder resolutions (pulses per revolution before quadrature decoding).
#[derive(Clone, Copy, Debug, PartialEq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
#[cfg_attr(feature = "serde", serde(deny_unknown_fields))]
pub struct Encoders {
    /// Motor 1 encoder, pulses per motor revolution.
    pub motor1_ppr: u32,
    /// Motor 2 encoder, pulses per motor revolution.
    pub motor2_ppr: u32,
    /// Link encoder, pulses per link revolution.
    pub link_ppr: u32,
    /// Counts per pulse from quadrature decoding (4 for x4).
    pub quadrature: u32,
}

/// Every physical parameter of the VSSEA. Build one with [`ActuatorConfig::paper_prototype`] or
/// from TOML, then call [`ActuatorConfig::validate`] (constructors in this crate do).
#[derive(Clone, Copy, Debug, PartialEq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
#[cfg_attr(feature = "serde", serde(deny_unknown_fields))]
pub struct ActuatorConfig {
    /// Leaf springs.
    pub leaf: LeafSprings,
    /// Mechanism geometry and relative damping.
    pub vsam: Vsam,
    /// Roller travel limits.
    pub rollers: Rollers,
    /// Ball screw.
    pub ball_screw: BallScrew,
    /// Motor 1 (equilibrium position), with its driver.
    pub motor1: Motor,
    /// Motor 1 gearbox.
    pub gear: Gear,
    /// Output link.
    pub link: Link,
    /// Motor 2 (stiffness, direct drive on the ball screw), with its driver.
    pub motor2: Motor,
    /// Encoders.
    pub encoders: Encoders,
}

impl Default for ActuatorConfig {
    fn default() -> Self {
        ActuatorConfig::paper_prototype()
    }
}

/// One field of the schema: dotted name, unit, inclusive range, accessors. Integer fields
/// (counts, pulses) are set from whole numbers only.
#[derive(Clone, Copy)]
pub struct Field {
    /// Dotted name, as in TOML (`leaf.thickness`).
    pub name: &'static str,
    /// SI unit (`"m"`, `"Pa"`, `"1"` for counts and ratios).
    pub unit: &'static str,
    /// Smallest allowed value.
    pub min: f64,
    /// Largest allowed value.
    pub max: f64,
    /// Whether the field holds a whole number.
    pub integer: bool,
    get: fn(&ActuatorConfig) -> f64,
    set: fn(&mut ActuatorConfig, f64),
}

impl Field {
    /// The field's value in `config`.
    pub fn get(&self, config: &ActuatorConfig) -> f64 {
        (self.get)(config)
    }
}

macro_rules! fields {
    ($( $sec:ident . $name:ident : $unit:literal, $min:expr, $max:expr, $kind:ident; )*) => {
        /// The schema: every field with its unit and allowed range (the one source of both).
        pub const FIELDS: &[Field] = &[$(
            Field {
                name: concat!(stringify!($sec), ".", stringify!($name)),
                unit: $unit,
                min: $min,
                max: $max,
                integer: fields!(@int $kind),
                get: |c| c.$sec.$name as f64,
                set: |c, v| c.$sec.$name = v as $kind,
            },
        )*];
    };
    (@int f64) => { false };
    (@int u32) => { true };
}

fields! {
    leaf.count: "1", 1.0, 64.0, u32;
    leaf.length: "m", 1e-3, 10.0, f64;
    leaf.width: "m", 1e-5, 1.0, f64;
    leaf.thickness: "m", 1e-6, 0.1, f64;
    leaf.youngs_modulus: "Pa", 1e6, 1e13, f64;
    leaf.yield_strength: "Pa", 1e5, 1e11, f64;
    vsam.lever_radius: "m", 1e-3, 5.0, f64;
    vsam.deflection_limit: "rad", 1e-3, 1.5, f64;
    vsam.relative_damping: "N m s/rad", 0.0, 1e6, f64;
    vsam.relative_friction: "N m", 0.0, 1e6, f64;
    rollers.min: "m", 1e-4, 10.0, f64;
    rollers.max: "m", 1e-4, 10.0, f64;
    ball_screw.lead: "m", 1e-5, 1.0, f64;
    ball_screw.efficiency: "1", 0.01, 1.0, f64;
    ball_screw.backdrive_efficiency: "1", 0.0, 1.0, f64;
    motor1.inertia: "kg m^2", 1e-9, 10.0, f64;
    motor1.viscous: "N m s/rad", 0.0, 1e3, f64;
    motor1.coulomb: "N m", 0.0, 1e3, f64;
    motor1.torque_constant: "N m/A", 1e-5, 100.0, f64;
    motor1.resistance: "Ohm", 0.0, 1e3, f64;
    motor1.current_continuous: "A", 1e-3, 1e4, f64;
    motor1.current_peak: "A", 1e-3, 1e4, f64;
    motor1.max_speed: "rad/s", 1e-2, 1e5, f64;
    motor1.speed_constant: "rad/(V s)", 1e-3, 1e5, f64;
    motor1.supply_voltage: "V", 0.1, 1e4, f64;
    motor1.output_voltage_ratio: "1", 0.01, 1.0, f64;
    motor1.current_bandwidth: "Hz", 1.0, 1e6, f64;
    gear.ratio: "1", 1.0, 1e5, f64;
    gear.inertia: "kg m^2", 0.0, 1e4, f64;
    gear.viscous: "N m s/rad", 0.0, 1e5, f64;
    gear.efficiency: "1", 0.01, 1.0, f64;
    gear.backdrive_efficiency: "1", 0.0, 1.0, f64;
    link.inertia: "kg m^2", 1e-7, 1e4, f64;
    link.viscous: "N m s/rad", 0.0, 1e5, f64;
    link.coulomb: "N m", 0.0, 1e5, f64;
    motor2.inertia: "kg m^2", 1e-9, 10.0, f64;
    motor2.viscous: "N m s/rad", 0.0, 1e3, f64;
    motor2.coulomb: "N m", 0.0, 1e3, f64;
    motor2.torque_constant: "N m/A", 1e-5, 100.0, f64;
    motor2.resistance: "Ohm", 0.0, 1e3, f64;
    motor2.current_continuous: "A", 1e-3, 1e4, f64;
    motor2.current_peak: "A", 1e-3, 1e4, f64;
    motor2.max_speed: "rad/s", 1e-2, 1e5, f64;
    motor2.speed_constant: "rad/(V s)", 1e-3, 1e5, f64;
    motor2.supply_voltage: "V", 0.1, 1e4, f64;
    motor2.output_voltage_ratio: "1", 0.01, 1.0, f64;
    motor2.current_bandwidth: "Hz", 1.0, 1e6, f64;
    encoders.motor1_ppr: "1", 1.0, 1e9, u32;
    encoders.motor2_ppr: "1", 1.0, 1e9, u32;
    encoders.link_ppr: "1", 1.0, 1e9, u32;
    encoders.quadrature: "1", 1.0, 4.0, u32;
}

impl ActuatorConfig {
    /// The documented default that reproduces the paper's headline numbers (Table I; Secs.
    /// II, IV). The paper gives no dimensions: each value below is a choice or a catalogue
    /// figure, justified in `docs/prototype.md` (section named in each comment).
    pub const fn paper_prototype() -> Self {
        ActuatorConfig {
            leaf: LeafSprings {
                count: 8,                      // paper Sec. II.B: eight leaf springs
                length: 0.100,                 // prototype.md "leaves": roller stays on at +-25 deg
                width: 0.009,                  // prototype.md "leaves"
                thickness: 0.0015, // prototype.md "leaves": stress below yield at +-25 deg
                youngs_modulus: 205e9, // prototype.md "material": 51CrV4 spring steel, EN 10083-3
                yield_strength: 1.20e9, // prototype.md "material": 51CrV4 spring temper
                profile: LeafProfile::Uniform, // the paper's model (Eqs. 5-9) is of uniform leaves
            },
            vsam: Vsam {
                lever_radius: 0.035, // prototype.md "leaves": fits the EC90 frame
                deflection_limit: 0.436_332_312_998_582_4, // 25 deg: paper Table I
                relative_damping: 1.5, // prototype.md "damping": 1-2 Nm s/rad, Fig. 10
                relative_friction: 0.0, // prototype.md "friction"
            },
            rollers: Rollers {
                min: 0.024_93, // prototype.md "roller travel": 985 Nm/rad at q = 0 (paper Sec. V)
                max: 0.089_89, // prototype.md "roller travel": 21 Nm/rad at q = 0 (paper Sec. V)
            },
            ball_screw: BallScrew {
                lead: 0.004,                // prototype.md "ball screw": 12 x 4 mm screw
                efficiency: 0.95, // prototype.md "ball screw": mu = 0.005, lead angle 5.9 deg
                backdrive_efficiency: 0.95, // prototype.md "ball screw": back-drivable
            },
            motor1: Motor {
                inertia: 3.06e-4,                     // maxon EC 90 flat 244879: 3060 g cm^2
                viscous: 1.295e-4, // EC 90 flat 244879: kt x no-load current 0.130 A / 2080 rpm
                coulomb: 0.0,      // prototype.md "friction"
                torque_constant: 0.217, // maxon EC 90 flat 244879 (48 V): 217 mNm/A
                resistance: 2.30,  // maxon EC 90 flat 244879: 2.30 Ohm
                current_continuous: 2.12, // EC 90 flat 244879 nominal current, set in the ESCON
                current_peak: 6.6, // ESCON limit: N kt I eff = 100 Nm < CSG-20-100's 107 Nm
                max_speed: 171.740_398_396_242, // EC 90 flat 244879 nominal 1640 rpm
                speed_constant: 4.607_669_225_265_03, // EC 90 flat 244879: 44.0 rpm/V
                supply_voltage: 48.0, // catalogue.md "ESCON": 48 V, the winding's nominal voltage
                output_voltage_ratio: 0.98, // ESCON 50/5: output voltage max. 0.98 +V_CC
                current_bandwidth: 2978.0, // catalogue.md "ESCON": 53.6 kHz PI sampling / 18
            },
            gear: Gear {
                ratio: 100.0,                                  // paper Sec. II.A: 1:100 harmonic drive
                inertia: 0.193,  // CSG-20-100 wave generator 0.193e-4 kg m^2 x N^2
                viscous: 0.0,    // prototype.md "friction"
                efficiency: 0.7, // CSD/CSG-20-100 catalogue curve, 60-80 %
                backdrive_efficiency: 0.571_428_571_428_571_4, // 2 - 1/0.7: the same mesh friction
            },
            link: Link {
                inertia: 0.03, // prototype.md "link": a few hundredths of kg m^2
                viscous: 0.01, // prototype.md "friction"
                coulomb: 0.0,  // prototype.md "friction"
            },
            motor2: Motor {
                inertia: 8.35e-5,        // EC 60 flat 625858 rotor 810 g cm^2 + 12 mm screw, 0.15 m
                viscous: 5.79e-5,        // EC 60 flat: kt x no-load current 0.497 A / 4300 rpm
                coulomb: 0.0,            // prototype.md "friction"
                torque_constant: 0.0525, // maxon EC 60 flat 625858: 52.5 mNm/A
                resistance: 0.293,       // maxon EC 60 flat 625858: 0.293 Ohm
                current_continuous: 5.0, // ESCON 50/5: 5 A continuous
                current_peak: 15.0,      // ESCON 50/5: 15 A peak (< 20 s)
                max_speed: 364.424_747_816_416, // EC 60 flat 625858 nominal 3480 rpm
                speed_constant: 19.058_995_431_778_5, // EC 60 flat 625858: 182 rpm/V
                supply_voltage: 24.0, // catalogue.md "ESCON": 24 V, the winding's nominal voltage
                output_voltage_ratio: 0.98, // ESCON 50/5: output voltage max. 0.98 +V_CC
                current_bandwidth: 2978.0, // catalogue.md "ESCON": 53.6 kHz PI sampling / 18
            },
            encoders: Encoders {
                motor1_ppr: 1000, // paper Sec. IV: 1000 ppr encoders at the motors
                motor2_ppr: 1000,
                link_ppr: 10000, // paper Sec. IV: 10000 ppr encoder at the link
                quadrature: 4,
            },
        }
    }

    /// Check every value against its allowed range and the cross-field constraints (the first
    /// error; [`for_each_error`](Self::for_each_error) gives them all).
    pub fn validate(&self) -> Result<(), ConfigError> {
        let mut first = None;
        self.for_each_error(|e| {
            first.get_or_insert(e);
        });
        first.map_or(Ok(()), Err)
    }

    /// Call `f` with every error of the configuration: each field outside its range, then each
    /// violated cross-field constraint (no allocation).
    pub fn for_each_error(&self, mut f: impl FnMut(ConfigError)) {
        for fd in FIELDS {
            let value = fd.get(self);
            if !(value.is_finite() && value >= fd.min && value <= fd.max) {
                f(ConfigError::OutOfRange {
                    field: fd.name,
                    value,
                    min: fd.min,
                    max: fd.max,
                });
            }
        }
        let rel = |field, value, relation, other, bound| ConfigError::Inconsistent {
            field,
            value,
            relation,
            other,
            bound,
        };
        if !(self.rollers.min < self.rollers.max) {
            f(rel(
                "rollers.min",
                self.rollers.min,
                "<",
                "rollers.max",
                self.rollers.max,
            ));
        }
        if !(self.rollers.max < self.leaf.length) {
            f(rel(
                "rollers.max",
                self.rollers.max,
                "<",
                "leaf.length",
                self.leaf.length,
            ));
        }
        if !(self.leaf.thickness < self.leaf.width) {
            f(rel(
                "leaf.thickness",
                self.leaf.thickness,
                "<",
                "leaf.width",
                self.leaf.width,
            ));
        }
        for (field, other, m) in [
            (
                "motor1.current_continuous",
                "motor1.current_peak",
                &self.motor1,
            ),
            (
                "motor2.current_continuous",
                "motor2.current_peak",
                &self.motor2,
            ),
        ] {
            if !(m.current_continuous <= m.current_peak) {
                f(rel(
                    field,
                    m.current_continuous,
                    "<=",
                    other,
                    m.current_peak,
                ));
            }
        }
        if let Err(e) = self.leaf.profile.validate(&self.leaf) {
            f(e);
        }
    }

    /// The value of the field `name` (dotted, as in [`FIELDS`]).
    pub fn get(&self, name: &str) -> Option<f64> {
        FIELDS.iter().find(|f| f.name == name).map(|f| f.get(self))
    }

    /// Set the field `name` after checking the value against its range (and, for integer
    /// fields, that it is whole). Cross-field constraints are checked by [`validate`](Self::validate).
    /// `Ok(false)` if there is no such field.
    pub fn set(&mut self, name: &str, value: f64) -> Result<bool, ConfigError> {
        let Some(f) = FIELDS.iter().find(|f| f.name == name) else {
            return Ok(false);
        };
        let whole = !f.integer || value == libm::trunc(value);
        if !(value.is_finite() && value >= f.min && value <= f.max && whole) {
            return Err(ConfigError::OutOfRange {
                field: f.name,
                value,
                min: f.min,
                max: f.max,
            });
        }
        (f.set)(self, value);
        Ok(true)
    }

    /// Whether both configurations have the same spring: the fields a torque map is built from
    /// are equal (the leaves with their profile, the lever radius, the deflection stop that sets
    /// the map's range, the roller travel and the screw lead that turns `x_r` into motor-2
    /// torque). A map of one then *is* the map of the other, bit for bit: inertias, friction,
    /// damping, efficiencies, motors and encoders do not enter it. What lets a fit of those
    /// parameters, or a sweep over them, share one map.
    pub fn same_spring(&self, other: &ActuatorConfig) -> bool {
        self.leaf == other.leaf
            && self.vsam.lever_radius == other.vsam.lever_radius
            && self.vsam.deflection_limit == other.vsam.deflection_limit
            && self.rollers == other.rollers
            && self.ball_screw.lead == other.ball_screw.lead
    }

    /// Second moment of area of one leaf about its bending axis, `w t^3 / 12`, m^4.
    pub fn leaf_second_moment(&self) -> f64 {
        let t = self.leaf.thickness;
        self.leaf.width * t * t * t / 12.0
    }

    /// Bending rigidity `E I` of one leaf, N m^2.
    pub fn leaf_rigidity(&self) -> f64 {
        self.leaf.youngs_modulus * self.leaf_second_moment()
    }

    /// Ball-screw transmission `eta = lead / (2 pi)`, m/rad (`x_r = eta q_m2`).
    pub fn eta(&self) -> f64 {
        self.ball_screw.lead / (2.0 * core::f64::consts::PI)
    }

    /// Peak output torque of motor 1 through the gear, `N kt I_peak efficiency`, Nm.
    pub fn peak_output_torque(&self) -> f64 {
        self.gear.ratio
            * self.motor1.torque_constant
            * self.motor1.current_peak
            * self.gear.efficiency
    }

    /// Maximum output speed of motor 1 through the gear, rad/s.
    pub fn max_output_speed(&self) -> f64 {
        self.motor1.max_speed / self.gear.ratio
    }
}

impl Motor {
    /// Back-EMF constant `1 / speed_constant`, V s/rad.
    pub fn back_emf_constant(&self) -> f64 {
        1.0 / self.speed_constant
    }

    /// Largest terminal voltage the driver can apply, `output_voltage_ratio * supply_voltage`, V.
    pub fn max_voltage(&self) -> f64 {
        self.output_voltage_ratio * self.supply_voltage
    }

    /// The largest torque (Nm, at the motor shaft) the motor can give in the direction of its
    /// speed `w` (rad/s, `w >= 0`) with the terminal voltage `voltage` (V) and the current limit
    /// `current` (A): `kt min(current, (voltage - w / k_n) / R)`, the catalogue's speed-torque
    /// line below the current limit (0 beyond the no-load speed). `R = 0` gives the current limit.
    pub fn torque_envelope(&self, w: f64, voltage: f64, current: f64) -> f64 {
        let i_v = if self.resistance > 0.0 {
            (voltage - w * self.back_emf_constant()) / self.resistance
        } else {
            f64::INFINITY
        };
        self.torque_constant * i_v.min(current).max(0.0)
    }
}

/// Reading a configuration file or document failed.
#[cfg(feature = "std")]
#[derive(Debug)]
pub enum ConfigFileError {
    /// The file could not be read or written.
    Io {
        /// The file.
        path: std::path::PathBuf,
        /// The operating system's error.
        error: std::io::Error,
    },
    /// The file is not UTF-8 text: the position of its first invalid byte.
    NotUtf8 {
        /// The file.
        path: std::path::PathBuf,
        /// Line of the first invalid byte (1-based).
        line: usize,
        /// Column (1-based, in characters).
        column: usize,
    },
    /// The TOML is malformed, or has unknown, missing, mistyped or out-of-range values, or
    /// values that contradict each other: every issue found, in file order.
    Toml {
        /// The file (`None` for a document given as text).
        path: Option<std::path::PathBuf>,
        /// The issues, each with its key, line and column.
        issues: std::vec::Vec<crate::diag::TomlIssue>,
    },
    /// The values parsed but do not validate (a configuration built in code).
    Invalid(ConfigError),
}

#[cfg(feature = "std")]
impl core::fmt::Display for ConfigFileError {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        match self {
            ConfigFileError::Io { path, error } => {
                write!(
                    f,
                    "cannot access configuration file {}: {error}",
                    path.display()
                )
            }
            ConfigFileError::NotUtf8 { path, line, column } => write!(
                f,
                "configuration file {} is not UTF-8 text (invalid byte at line {line}, column \
                 {column})",
                path.display()
            ),
            ConfigFileError::Toml { path, issues } => {
                let n = issues.len();
                match path {
                    Some(p) => write!(f, "invalid configuration file {}", p.display())?,
                    None => write!(f, "invalid configuration TOML")?,
                }
                if n == 1 {
                    write!(f, ": {}", issues[0])
                } else {
                    write!(f, " ({n} errors):")?;
                    for i in issues {
                        write!(f, "\n  {i}")?;
                    }
                    Ok(())
                }
            }
            ConfigFileError::Invalid(e) => write!(f, "{e}"),
        }
    }
}

#[cfg(feature = "std")]
impl std::error::Error for ConfigFileError {}

/// The layout of the configuration file this vssea writes: `version = 1` at the top of every
/// file [`ActuatorConfig::to_toml_string`] gives.
///
/// Version 1 is the layout of every file written so far, whether it carries the key or not: a
/// file without `version` is read as version 1. A file of a newer version is refused (its
/// layout is unknown here), naming the field, its value and [`SUPPORTED_VERSIONS`].
pub const CONFIG_VERSION: u32 = 1;

/// The configuration file versions this vssea reads (older ones are migrated on reading).
pub const SUPPORTED_VERSIONS: core::ops::RangeInclusive<u32> = 1..=CONFIG_VERSION;

/// One step of the file layout: rewrites a document of version `n` in place into version
/// `n + 1` (renamed or moved keys, a changed unit), or says why it cannot.
#[cfg(feature = "std")]
pub type Migration = fn(&mut toml::Table) -> Result<(), std::string::String>;

/// The layout steps, oldest first: `MIGRATIONS[k]` turns version `k + 1` into `k + 2`, so
/// `MIGRATIONS.len() + 1 == CONFIG_VERSION`. Empty while version 1 is the only layout; a change
/// of the layout bumps [`CONFIG_VERSION`] and adds its step here, so every older file still
/// reads (through [`migrate_table`]) and [`ActuatorConfig::migrate_toml`] rewrites it.
#[cfg(feature = "std")]
pub const MIGRATIONS: &[Migration] = &[];

/// Bring `doc` (a configuration document of version `from`) to the newest version `steps`
/// know (`steps.len() + 1`), applying `steps[from - 1..]` in order, and set its `version` key
/// to that version. Returns the version reached, or the first step's error with the version
/// it was migrating from. `from` outside `1..=steps.len() + 1` is refused.
#[cfg(feature = "std")]
pub fn migrate_table(
    doc: &mut toml::Table,
    from: u32,
    steps: &[Migration],
) -> Result<u32, std::string::String> {
    let newest = steps.len() as u32 + 1;
    if !(1..=newest).contains(&from) {
        return Err(std::format!(
            "version = {from}: no migration from it; supported versions: 1 to {newest}"
        ));
    }
    for (k, step) in steps.iter().enumerate().skip(from as usize - 1) {
        step(doc).map_err(|e| std::format!("migrating version {} to {}: {e}", k + 1, k + 2))?;
    }
    doc.insert("version".into(), toml::Value::Integer(i64::from(newest)));
    Ok(newest)
}

/// The `version` of a configuration document: `Ok(1)` when absent (every file written before
/// the key existed has the version-1 layout), the issue naming the field, the value and the
/// supported versions when it is not a whole number in [`SUPPORTED_VERSIONS`].
#[cfg(feature = "std")]
fn file_version(text: &str, doc: &toml::de::DeTable<'_>) -> Result<u32, crate::diag::TomlIssue> {
    use toml::de::DeValue;
    let Some((k, v)) = doc.iter().find(|(k, _)| k.get_ref() == "version") else {
        return Ok(1);
    };
    let raw = text.get(v.span()).unwrap_or("").trim();
    let supported = std::format!(
        "supported versions: {} to {}",
        SUPPORTED_VERSIONS.start(),
        SUPPORTED_VERSIONS.end()
    );
    let message = match v.get_ref() {
        DeValue::Integer(i) => match i64::from_str_radix(i.as_str(), i.radix()) {
            Ok(n) if (1..=i64::from(CONFIG_VERSION)).contains(&n) => return Ok(n as u32),
            Ok(n) if n > i64::from(CONFIG_VERSION) => std::format!(
                "version = {raw}: the file has a newer layout than this vssea ({}) reads; {supported} \
                 (upgrade vssea to read it)",
                env!("CARGO_PKG_VERSION")
            ),
            _ => std::format!("version = {raw}: not a configuration version; {supported}"),
        },
        other => std::format!(
            "version = {raw}: expected a whole number (the file layout's version), found {}; {supported}",
            other.type_str()
        ),
    };
    Err(crate::diag::TomlIssue::at(
        text,
        k.span().start,
        Some("version".into()),
        message,
    ))
}

/// `text` (a document of version `from`) migrated to [`CONFIG_VERSION`] by [`MIGRATIONS`].
#[cfg(feature = "std")]
fn migrate_text(
    text: &str,
    from: u32,
) -> Result<std::string::String, std::vec::Vec<crate::diag::TomlIssue>> {
    use crate::diag::TomlIssue;
    let mut doc: toml::Table =
        toml::from_str(text).map_err(|e| std::vec![TomlIssue::from_toml(text, &e)])?;
    migrate_table(&mut doc, from, MIGRATIONS).map_err(|message| {
        std::vec![TomlIssue {
            key: Some("version".into()),
            line: 0,
            column: 0,
            message,
        }]
    })?;
    Ok(toml::to_string(&doc).expect("a parsed TOML table always serializes"))
}

/// The tables of the configuration file, in schema order.
#[cfg(feature = "std")]
const SECTIONS: [&str; 9] = [
    "leaf",
    "vsam",
    "rollers",
    "ball_screw",
    "motor1",
    "gear",
    "link",
    "motor2",
    "encoders",
];

#[cfg(feature = "std")]
impl ActuatorConfig {
    /// Parse and validate a TOML document. Every field is required and unknown fields are
    /// rejected: no value is ever silently defaulted (write a full file with `to_toml_string`).
    /// The one optional table is `[leaf.profile]`: absent, the leaf is the uniform one its
    /// fields describe (what every file written before profiles existed means).
    /// Every problem is reported at once, each with its key, line and column: syntax errors,
    /// unknown tables and keys, missing keys, values of the wrong type or out of range, and
    /// cross-field constraints.
    pub fn from_toml_str(text: &str) -> Result<Self, ConfigFileError> {
        Self::parse_toml(text).map_err(|issues| ConfigFileError::Toml { path: None, issues })
    }

    fn parse_toml(text: &str) -> Result<Self, std::vec::Vec<crate::diag::TomlIssue>> {
        use crate::diag::TomlIssue;
        use std::format;
        use toml::de::{DeTable, DeValue};
        let (doc, errors) = DeTable::parse_recoverable(text);
        if !errors.is_empty() {
            return Err(errors
                .iter()
                .map(|e| TomlIssue::from_toml(text, e))
                .collect());
        }
        let mut issues = std::vec::Vec::new();
        let issue = |offset: usize, key: &str, message: std::string::String| {
            TomlIssue::at(text, offset, Some(key.into()), message)
        };
        let doc = doc.get_ref();
        // The layout's version first: a newer file's tables mean something unknown here.
        let version = file_version(text, doc).map_err(|i| std::vec![i])?;
        if version < CONFIG_VERSION {
            return Self::parse_toml(&migrate_text(text, version)?);
        }
        let mut profile_at = None;
        // Unknown or malformed tables and keys.
        for (k, v) in doc.iter() {
            let name: &str = k.get_ref();
            if name == "version" {
                continue; // read above
            }
            let Some(section) = SECTIONS.iter().find(|s| **s == name) else {
                issues.push(issue(
                    k.span().start,
                    name,
                    format!(
                        "unknown table `{name}`, expected `version` or one of {}",
                        SECTIONS.join(", ")
                    ),
                ));
                continue;
            };
            let Some(t) = v.get_ref().as_table() else {
                issues.push(issue(
                    k.span().start,
                    name,
                    format!(
                        "`{name}` must be a table ([{name}]), not a {}",
                        v.get_ref().type_str()
                    ),
                ));
                continue;
            };
            for (k2, _) in t.iter() {
                let full = format!("{section}.{}", k2.get_ref());
                if full == "leaf.profile" {
                    profile_at = Some(k2.span().start);
                    continue; // a table of its own, read below
                }
                if !FIELDS.iter().any(|f| f.name == full) {
                    let known: std::vec::Vec<&str> = FIELDS
                        .iter()
                        .filter_map(|f| {
                            f.name
                                .strip_prefix(section)
                                .and_then(|n| n.strip_prefix('.'))
                        })
                        .collect();
                    issues.push(issue(
                        k2.span().start,
                        &full,
                        format!("unknown key `{full}`, expected one of {}", known.join(", ")),
                    ));
                }
            }
        }
        // Every field: present, of the right type, in range.
        let mut cfg = ActuatorConfig::paper_prototype();
        let mut spans: std::vec::Vec<(&'static str, usize)> = std::vec::Vec::new();
        for f in FIELDS {
            let (section, key) = f.name.split_once('.').unwrap_or((f.name, ""));
            let range = format!("[{}, {}]", f.min, f.max);
            let kind = if f.integer {
                "a whole number"
            } else {
                "a number"
            };
            let table = doc.iter().find(|(k, _)| k.get_ref() == section);
            let Some((tk, tv)) = table else {
                issues.push(TomlIssue {
                    key: Some(f.name.into()),
                    line: 1,
                    column: 1,
                    message: format!(
                        "missing key `{}` ({kind}, {}, in {range}): the table [{section}] is missing",
                        f.name, f.unit
                    ),
                });
                continue;
            };
            let Some(t) = tv.get_ref().as_table() else {
                continue;
            };
            let Some((_, v)) = t.iter().find(|(k, _)| k.get_ref() == key) else {
                issues.push(issue(
                    tk.span().start,
                    f.name,
                    format!("missing key `{}` ({kind}, {}, in {range})", f.name, f.unit),
                ));
                continue;
            };
            let at = v.span().start;
            let value = match v.get_ref() {
                DeValue::Integer(i) => i64::from_str_radix(i.as_str(), i.radix())
                    .ok()
                    .map(|x| x as f64),
                DeValue::Float(x) if !f.integer => x.as_str().parse::<f64>().ok(),
                _ => None,
            };
            let Some(value) = value else {
                let raw = text.get(v.span()).unwrap_or("").trim();
                issues.push(issue(
                    at,
                    f.name,
                    format!(
                        "{} = {raw}: expected {kind} ({}) in {range}, found {}",
                        f.name,
                        f.unit,
                        v.get_ref().type_str()
                    ),
                ));
                continue;
            };
            spans.push((f.name, at));
            if let Err(e) = cfg.set(f.name, value) {
                issues.push(issue(at, f.name, format!("{e}")));
            }
        }
        // The leaf's profile ([leaf.profile], optional: absent is the uniform leaf the fields
        // describe). Its own deserializer checks its kind, keys and list lengths.
        if let Some(at) = profile_at {
            #[derive(serde::Deserialize)]
            struct Doc {
                leaf: Leaf,
            }
            #[derive(serde::Deserialize)]
            struct Leaf {
                profile: LeafProfile,
            }
            match toml::from_str::<Doc>(text) {
                Ok(d) => cfg.leaf.profile = d.leaf.profile,
                Err(e) => {
                    let mut i = TomlIssue::from_toml(text, &e);
                    if i.key.is_none() {
                        i = TomlIssue::at(text, at, Some("leaf.profile".into()), i.message);
                    }
                    issues.push(i);
                }
            }
        }
        if issues.is_empty() {
            cfg.for_each_error(|e| {
                let field = match e {
                    ConfigError::OutOfRange { field, .. }
                    | ConfigError::Inconsistent { field, .. } => field,
                };
                let at = spans
                    .iter()
                    .find(|(n, _)| *n == field)
                    .map(|s| s.1)
                    .or(profile_at.filter(|_| field.starts_with("leaf.profile")))
                    .unwrap_or(0);
                issues.push(issue(at, field, format!("{e}")));
            });
        }
        if issues.is_empty() {
            Ok(cfg)
        } else {
            issues.sort_by_key(|i| (i.line, i.column));
            Err(issues)
        }
    }

    /// The configuration as a TOML document of the current layout (`version =`
    /// [`CONFIG_VERSION`] first, then every field; round-trips exactly).
    pub fn to_toml_string(&self) -> std::string::String {
        std::format!("version = {CONFIG_VERSION}\n\n{}", self.tables_toml())
    }

    /// The tables alone (what a map header and a device configuration embed).
    fn tables_toml(&self) -> std::string::String {
        toml::to_string(self).expect("a config of plain numbers always serializes")
    }

    /// [`to_toml_string`](Self::to_toml_string) with every field's unit and allowed range as a
    /// comment after its value, and the cross-field rules in the header. Comments are not
    /// data: the text parses to the same configuration.
    pub fn to_toml_commented(&self) -> std::string::String {
        use core::fmt::Write;
        let mut out = std::format!(
            "# vssea actuator configuration, file layout version {CONFIG_VERSION}. SI units and radians;\n\
             # after each value: its unit and allowed range (inclusive). Also required:\n\
             # rollers.min < rollers.max < leaf.length, leaf.thickness < leaf.width,\n\
             # motor1/motor2 current_continuous <= current_peak. The optional [leaf.profile]\n\
             # shapes the leaf along its length (kind = \"tapered\", \"stepped\" or \"table\"; SI\n\
             # units); absent, the leaf is the uniform one [leaf] describes.\n\
             version = {CONFIG_VERSION}\n\n"
        );
        let mut section = "";
        for line in self.tables_toml().lines() {
            let t = line.trim();
            if let Some(name) = t.strip_prefix('[').and_then(|r| r.strip_suffix(']')) {
                section = name;
            }
            let field = t.split_once('=').and_then(|(k, _)| {
                let name = std::format!("{section}.{}", k.trim());
                FIELDS.iter().find(|f| f.name == name)
            });
            match field {
                Some(f) => {
                    let unit = match (f.unit, f.integer) {
                        ("1", true) => "count (whole number)",
                        ("1", false) => "dimensionless",
                        (u, _) => u,
                    };
                    let _ = writeln!(out, "{line}  # {unit}, in [{}, {}]", f.min, f.max);
                }
                None => {
                    out.push_str(line);
                    out.push('\n');
                }
            }
        }
        out
    }

    /// Rewrite a configuration document of any supported version (one without `version` is
    /// version 1) into the current layout: the steps of [`MIGRATIONS`] from its version on,
    /// then checked as [`from_toml_str`](Self::from_toml_str) checks a file, and written as
    /// [`to_toml_string`](Self::to_toml_string) writes it. A newer version is refused naming
    /// the field, the value and the supported versions.
    pub fn migrate_toml(text: &str) -> Result<std::string::String, ConfigFileError> {
        Self::from_toml_str(text).map(|c| c.to_toml_string())
    }

    /// Read and validate a TOML file: I/O errors and every problem of the text name the file.
    pub fn from_toml_file(path: &std::path::Path) -> Result<Self, ConfigFileError> {
        let bytes = std::fs::read(path).map_err(|error| ConfigFileError::Io {
            path: path.to_path_buf(),
            error,
        })?;
        let text =
            crate::diag::utf8(&bytes).map_err(|(line, column)| ConfigFileError::NotUtf8 {
                path: path.to_path_buf(),
                line,
                column,
            })?;
        Self::parse_toml(text).map_err(|issues| ConfigFileError::Toml {
            path: Some(path.to_path_buf()),
            issues,
        })
    }

    /// Write the configuration to a TOML file.
    pub fn to_toml_file(&self, path: &std::path::Path) -> Result<(), ConfigFileError> {
        std::fs::write(path, self.to_toml_string()).map_err(|error| ConfigFileError::Io {
            path: path.to_path_buf(),
            error,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn prototype_validates() {
        ActuatorConfig::paper_prototype().validate().unwrap();
    }

    #[test]
    fn errors_name_field_value_and_range() {
        let mut c = ActuatorConfig::paper_prototype();
        c.leaf.thickness = -1.0;
        let e = c.validate().unwrap_err();
        assert_eq!(
            e,
            ConfigError::OutOfRange {
                field: "leaf.thickness",
                value: -1.0,
                min: 1e-6,
                max: 0.1
            }
        );
        let mut c = ActuatorConfig::paper_prototype();
        c.rollers.max = 0.2;
        let msg = std::format!("{}", c.validate().unwrap_err());
        assert!(
            msg.contains("rollers.max = 0.2") && msg.contains("leaf.length = 0.1"),
            "{msg}"
        );
        let mut c = ActuatorConfig::paper_prototype();
        c.gear.ratio = f64::NAN;
        assert!(matches!(
            c.validate(),
            Err(ConfigError::OutOfRange {
                field: "gear.ratio",
                ..
            })
        ));
    }

    #[test]
    fn every_field_is_reachable_by_name() {
        let c = ActuatorConfig::paper_prototype();
        assert_eq!(FIELDS.len(), 51);
        for f in FIELDS {
            let mut d = c;
            let v = f.get(&c);
            assert_eq!(d.get(f.name), Some(v));
            assert!(d.set(f.name, v).unwrap());
            assert_eq!(d, c);
            assert!(d.set(f.name, f.max * 2.0 + 1.0).is_err(), "{}", f.name);
        }
        let mut d = c;
        assert_eq!(d.set("leaf.colour", 1.0), Ok(false));
        assert!(d.set("leaf.count", 7.5).is_err());
    }

    #[test]
    fn toml_round_trip_is_exact() {
        let c = ActuatorConfig::paper_prototype();
        let text = c.to_toml_string();
        assert!(text.starts_with("version = 1\n"), "{text}");
        assert_eq!(ActuatorConfig::from_toml_str(&text).unwrap(), c);
    }

    /// The commented document parses to the same configuration (also with a profiled leaf,
    /// whose table has no schema fields), and every schema field's line carries its own unit
    /// and range.
    #[test]
    fn commented_toml_round_trips_and_names_every_unit_and_range() {
        let mut c = ActuatorConfig::paper_prototype();
        for cfg in [c, {
            c.leaf.profile = LeafProfile::Tapered {
                width_tip: 0.009,
                thickness_tip: 0.001,
            };
            c
        }] {
            let text = cfg.to_toml_commented();
            assert_eq!(ActuatorConfig::from_toml_str(&text).unwrap(), cfg, "{text}");
            assert_eq!(
                ActuatorConfig::migrate_toml(&text).unwrap(),
                cfg.to_toml_string()
            );
            for f in FIELDS {
                let (section, key) = f.name.split_once('.').unwrap();
                let start = text.find(&std::format!("[{section}]\n")).unwrap();
                let line = text[start..]
                    .lines()
                    .find(|l| l.starts_with(&std::format!("{key} = ")))
                    .unwrap();
                let (value, comment) = line.split_once("  # ").unwrap();
                let v: f64 = value.split_once(" = ").unwrap().1.parse().unwrap();
                assert_eq!(v, f.get(&cfg), "{line}");
                assert!(
                    comment.ends_with(&std::format!(", in [{}, {}]", f.min, f.max)),
                    "{line}"
                );
                if f.unit != "1" {
                    assert!(comment.starts_with(&std::format!("{}, ", f.unit)), "{line}");
                }
            }
        }
        let text = ActuatorConfig::paper_prototype().to_toml_commented();
        assert!(
            text.contains("\nthickness = 0.0015  # m, in [0.000001, 0.1]\n"),
            "{text}"
        );
        assert!(
            text.contains("\ncount = 8  # count (whole number), in [1, 64]\n"),
            "{text}"
        );
        assert!(
            text.contains("\nefficiency = 0.95  # dimensionless, in [0.01, 1]\n"),
            "{text}"
        );
    }

    /// A file written before the `version` key existed is version 1: it reads unchanged and
    /// migrates to the current layout.
    #[test]
    fn unversioned_file_is_version_one_and_migrates() {
        let c = ActuatorConfig::paper_prototype();
        let old = c.tables_toml();
        assert!(!old.contains("version"));
        assert_eq!(ActuatorConfig::from_toml_str(&old).unwrap(), c);
        let migrated = ActuatorConfig::migrate_toml(&old).unwrap();
        assert_eq!(migrated, c.to_toml_string());
        assert!(migrated.starts_with(&std::format!("version = {CONFIG_VERSION}\n")));
        assert_eq!(MIGRATIONS.len() as u32 + 1, CONFIG_VERSION);
        assert_eq!(*SUPPORTED_VERSIONS.end(), CONFIG_VERSION);
    }

    /// A version this vssea does not know is refused naming the field, the value and the
    /// supported versions; so are a version that is not a whole number and version 0.
    #[test]
    fn unknown_version_is_refused_naming_field_value_and_supported() {
        let body = ActuatorConfig::paper_prototype().tables_toml();
        for (v, says) in [
            ("2", "version = 2: the file has a newer layout"),
            ("0", "version = 0: not a configuration version"),
            ("-3", "version = -3: not a configuration version"),
            ("\"1\"", "version = \"1\": expected a whole number"),
            ("1.0", "version = 1.0: expected a whole number"),
        ] {
            let text = std::format!("version = {v}\n{body}");
            let e = ActuatorConfig::from_toml_str(&text).unwrap_err();
            let ConfigFileError::Toml { issues, .. } = &e else {
                panic!("{e}")
            };
            assert_eq!(issues.len(), 1, "{e}");
            assert_eq!(issues[0].key.as_deref(), Some("version"), "{e}");
            assert_eq!((issues[0].line, issues[0].column), (1, 1), "{e}");
            assert!(issues[0].message.contains(says), "{e}");
            assert!(
                issues[0].message.contains("supported versions: 1 to 1"),
                "{e}"
            );
            assert!(ActuatorConfig::migrate_toml(&text).is_err());
        }
    }

    /// The migration chain on a layout history made up for the test (the real one has a single
    /// version): version 1 named the thickness `t` in mm, version 2 renamed it, version 3 made
    /// it metres. Each document is brought to the newest version by exactly its own steps.
    #[test]
    fn migration_chain_applies_the_steps_from_the_files_version_in_order() {
        fn rename(d: &mut toml::Table) -> Result<(), std::string::String> {
            let leaf = d["leaf"].as_table_mut().ok_or("no [leaf]")?;
            let t = leaf.remove("t").ok_or("leaf.t is missing")?;
            leaf.insert("thickness_mm".into(), t);
            Ok(())
        }
        fn metres(d: &mut toml::Table) -> Result<(), std::string::String> {
            let leaf = d["leaf"].as_table_mut().ok_or("no [leaf]")?;
            let mm = leaf
                .remove("thickness_mm")
                .and_then(|v| v.as_float())
                .ok_or("leaf.thickness_mm is missing")?;
            leaf.insert("thickness".into(), toml::Value::Float(mm * 1e-3));
            Ok(())
        }
        let steps: &[Migration] = &[rename, metres];
        let c = ActuatorConfig::paper_prototype();
        let v1 = c.tables_toml().replacen("thickness = 0.0015", "t = 1.5", 1);
        let mut doc: toml::Table = toml::from_str(&v1).unwrap();
        assert_eq!(migrate_table(&mut doc, 1, steps), Ok(3));
        assert_eq!(doc["version"].as_integer(), Some(3));
        doc.remove("version");
        assert_eq!(
            ActuatorConfig::from_toml_str(&toml::to_string(&doc).unwrap()).unwrap(),
            c
        );
        // A version-2 file takes the second step only.
        let v2 = c
            .tables_toml()
            .replacen("thickness = 0.0015", "thickness_mm = 1.5", 1);
        let mut doc: toml::Table = toml::from_str(&v2).unwrap();
        assert_eq!(migrate_table(&mut doc, 2, steps), Ok(3));
        assert_eq!(doc["leaf"]["thickness"].as_float(), Some(1.5e-3));
        // The newest version takes none; unknown versions and failing steps say which.
        let mut doc: toml::Table = toml::from_str(&c.tables_toml()).unwrap();
        assert_eq!(migrate_table(&mut doc, 3, steps), Ok(3));
        let e = migrate_table(&mut doc, 4, steps).unwrap_err();
        assert!(
            e.contains("version = 4") && e.contains("supported versions: 1 to 3"),
            "{e}"
        );
        let e = migrate_table(&mut doc, 1, steps).unwrap_err();
        assert_eq!(e, "migrating version 1 to 2: leaf.t is missing");
    }

    /// Every problem of a file at once, each with its key, line and column: a wrong type, a
    /// missing key, an out-of-range value, an unknown key, a syntax error.
    #[test]
    fn toml_errors_name_key_line_and_column_all_at_once() {
        let full = ActuatorConfig::paper_prototype().to_toml_string();
        let line_of = |t: &str, pat: &str| t.lines().position(|l| l.starts_with(pat)).unwrap() + 1;
        let bad = full
            .replacen("thickness = 0.0015", "thickness = \"abc\"", 1)
            .replacen("ratio = 100.0", "ratio = 0.5", 1);
        // motor1.inertia is the first `inertia` line: drop it.
        let k = bad.find("inertia =").unwrap();
        let end = k + bad[k..].find('\n').unwrap() + 1;
        let bad = std::format!("{}{}", &bad[..k], &bad[end..]);
        let e = ActuatorConfig::from_toml_str(&bad).unwrap_err();
        let ConfigFileError::Toml { issues, .. } = &e else {
            panic!("{e}")
        };
        let msg = std::format!("{e}");
        assert_eq!(issues.len(), 3, "{msg}");
        let thick = &issues
            .iter()
            .find(|i| i.key.as_deref() == Some("leaf.thickness"))
            .unwrap();
        assert_eq!(
            (thick.line, thick.column),
            (line_of(&bad, "thickness"), 13),
            "{msg}"
        );
        assert!(
            thick
                .message
                .contains("expected a number (m) in [0.000001, 0.1], found string"),
            "{msg}"
        );
        let missing = issues
            .iter()
            .find(|i| i.key.as_deref() == Some("motor1.inertia"))
            .unwrap();
        assert!(
            missing.message.contains("missing key `motor1.inertia`"),
            "{msg}"
        );
        assert_eq!(missing.line, line_of(&bad, "[motor1]"), "{msg}");
        let ratio = issues
            .iter()
            .find(|i| i.key.as_deref() == Some("gear.ratio"))
            .unwrap();
        assert!(ratio
            .message
            .contains("gear.ratio = 0.5 is outside the allowed range [1, 100000]"));
        assert_eq!(ratio.line, line_of(&bad, "ratio"));
        // Syntax errors: line and column.
        let e = ActuatorConfig::from_toml_str("[leaf\ncount = 8\n").unwrap_err();
        let ConfigFileError::Toml { issues, .. } = &e else {
            panic!("{e}")
        };
        assert_eq!((issues[0].line, issues[0].column), (1, 6), "{e}");
        // Cross-field constraints, with the position of the field.
        let bad = full.replacen("max = 0.08989", "max = 0.02", 1);
        let e = std::format!("{}", ActuatorConfig::from_toml_str(&bad).unwrap_err());
        assert!(
            e.contains("(rollers.max): rollers.max = 0.02 must be > rollers.min")
                || e.contains("rollers.min = 0.02493 must be < rollers.max = 0.02"),
            "{e}"
        );
    }

    #[test]
    fn toml_rejects_unknown_missing_and_invalid_fields() {
        let full = ActuatorConfig::paper_prototype().to_toml_string();
        let typo = full.replace("thickness =", "thicknes =");
        let e = ActuatorConfig::from_toml_str(&typo).unwrap_err();
        assert!(std::format!("{e}").contains("thicknes"), "{e}");
        let missing: std::string::String = full
            .lines()
            .filter(|l| !l.starts_with("width"))
            .map(|l| std::format!("{l}\n"))
            .collect();
        let e = ActuatorConfig::from_toml_str(&missing).unwrap_err();
        assert!(std::format!("{e}").contains("width"), "{e}");
        let bad = full.replace("ratio = 100.0", "ratio = 0.5");
        let e = ActuatorConfig::from_toml_str(&bad).unwrap_err();
        assert!(std::format!("{e}").contains("gear.ratio = 0.5"), "{e}");
    }
}
