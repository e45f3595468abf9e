//! The shape of a leaf along its length: its bending stiffness `EI(s)` and thickness `t(s)`,
//! `s` the arc length from the clamp (m).
//!
//! The paper names the leaf shape as a design lever (Sec. V: "stiffness characteristic can be
//! tuned using the different number, material, and shape of leaf springs"), while its beam model
//! (Eqs. 5-9) and our closed form (`elastica`) hold for a uniform leaf only. A [`LeafProfile`]
//! describes any other shape; [`leaf`](crate::mechanism::leaf) solves it by shooting.
//!
//! Units: lengths m, rigidity N m^2, Young's modulus Pa. Profiles are plain `Copy` data with a
//! fixed capacity ([`MAX_PROFILE_POINTS`] values per list): no allocation anywhere.

use crate::config::LeafSprings;
use crate::error::ConfigError;

/// Most values a profile list ([`Points`]) holds: table nodes, or steps plus one.
pub const MAX_PROFILE_POINTS: usize = 32;

/// A list of at most [`MAX_PROFILE_POINTS`] numbers (fixed capacity, no allocation). Unused
/// slots are always zero, so equality compares the list.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Points {
    len: usize,
    v: [f64; MAX_PROFILE_POINTS],
}

impl Points {
    /// The list of `values`; `None` if there are more than [`MAX_PROFILE_POINTS`].
    pub fn from_slice(values: &[f64]) -> Option<Self> {
        if values.len() > MAX_PROFILE_POINTS {
            return None;
        }
        let mut v = [0.0; MAX_PROFILE_POINTS];
        v[..values.len()].copy_from_slice(values);
        Some(Points {
            len: values.len(),
            v,
        })
    }

    /// The values.
    pub fn as_slice(&self) -> &[f64] {
        &self.v[..self.len]
    }

    /// Number of values.
    pub fn len(&self) -> usize {
        self.len
    }

    /// Whether the list is empty.
    pub fn is_empty(&self) -> bool {
        self.len == 0
    }
}

/// Which kind of profile (the `kind` key of `[leaf.profile]` in TOML).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum ProfileKind {
    /// `"uniform"`.
    Uniform,
    /// `"tapered"`.
    Tapered,
    /// `"stepped"`.
    Stepped,
    /// `"table"`.
    Table,
}

impl ProfileKind {
    /// Every kind with its TOML name.
    pub const ALL: [(ProfileKind, &'static str); 4] = [
        (ProfileKind::Uniform, "uniform"),
        (ProfileKind::Tapered, "tapered"),
        (ProfileKind::Stepped, "stepped"),
        (ProfileKind::Table, "table"),
    ];

    /// The TOML name.
    pub fn name(self) -> &'static str {
        match self {
            ProfileKind::Uniform => "uniform",
            ProfileKind::Tapered => "tapered",
            ProfileKind::Stepped => "stepped",
            ProfileKind::Table => "table",
        }
    }

    /// The kind named `name`, if any.
    pub fn from_name(name: &str) -> Option<Self> {
        Self::ALL.iter().find(|(_, n)| *n == name).map(|(k, _)| *k)
    }
}

/// The shape of every leaf (all leaves are identical). `leaf.width` and `leaf.thickness` of
/// [`LeafSprings`] are the section at the clamp for `Uniform` and `Tapered`, the section beyond
/// the last step for `Stepped`; a `Table` gives the whole leaf and does not use them.
#[derive(Clone, Copy, Debug, PartialEq, Default)]
pub enum LeafProfile {
    /// One section, `leaf.width` x `leaf.thickness`, from the clamp to the end: the closed form
    /// (`elastica::roller_contact`) applies. The default.
    #[default]
    Uniform,
    /// Width and thickness linear in `s`, from `leaf.width`, `leaf.thickness` at the clamp to
    /// these values at the free end (`s = leaf.length`), m.
    Tapered {
        /// Width at the free end, m.
        width_tip: f64,
        /// Thickness at the free end, m.
        thickness_tip: f64,
    },
    /// Piecewise constant sections: section `k` (`width[k]` x `thickness[k]`, m) runs from
    /// `end[k - 1]` (0 for the first) to `end[k]` (m from the clamp, increasing, below
    /// `leaf.length`); beyond the last step the leaf has `leaf.width` x `leaf.thickness`.
    Stepped {
        /// Where each step ends, m from the clamp.
        end: Points,
        /// Width of each step, m.
        width: Points,
        /// Thickness of each step, m.
        thickness: Points,
    },
    /// `EI(s)` and `t(s)` at nodes `s[k]` (m, from 0 to `leaf.length`, increasing), linear
    /// between them. `rigidity[k]` is `E I` (N m^2) with `E = leaf.youngs_modulus`;
    /// `thickness[k]` (m) gives the bending stress `E t kappa / 2` and, with `EI`, the width
    /// (`12 EI / (E t^3)`) for the leaf's volume.
    Table {
        /// Node positions, m from the clamp.
        s: Points,
        /// `E I` at each node, N m^2.
        rigidity: Points,
        /// Thickness at each node, m.
        thickness: Points,
    },
}

/// A profile list given to [`LeafProfile::from_parts`]: `None` when absent.
pub type Part<'a> = Option<&'a [f64]>;

impl LeafProfile {
    /// Whether this is the uniform leaf (the closed form applies).
    pub fn is_uniform(&self) -> bool {
        matches!(self, LeafProfile::Uniform)
    }

    /// The kind of profile.
    pub fn kind(&self) -> ProfileKind {
        match self {
            LeafProfile::Uniform => ProfileKind::Uniform,
            LeafProfile::Tapered { .. } => ProfileKind::Tapered,
            LeafProfile::Stepped { .. } => ProfileKind::Stepped,
            LeafProfile::Table { .. } => ProfileKind::Table,
        }
    }

    /// A profile from its kind and the keys of `[leaf.profile]` (what TOML and the bindings
    /// give): the keys the kind needs must be present and no others. Values are checked by
    /// [`validate`](Self::validate) (with the rest of the leaf).
    #[allow(clippy::too_many_arguments)]
    pub fn from_parts(
        kind: ProfileKind,
        width_tip: Option<f64>,
        thickness_tip: Option<f64>,
        end: Part<'_>,
        width: Part<'_>,
        thickness: Part<'_>,
        s: Part<'_>,
        rigidity: Part<'_>,
    ) -> Result<Self, ProfileError> {
        let present = [
            ("width_tip", width_tip.is_some()),
            ("thickness_tip", thickness_tip.is_some()),
            ("end", end.is_some()),
            ("width", width.is_some()),
            ("thickness", thickness.is_some()),
            ("s", s.is_some()),
            ("rigidity", rigidity.is_some()),
        ];
        let needs: &[&str] = match kind {
            ProfileKind::Uniform => &[],
            ProfileKind::Tapered => &["width_tip", "thickness_tip"],
            ProfileKind::Stepped => &["end", "width", "thickness"],
            ProfileKind::Table => &["s", "rigidity", "thickness"],
        };
        for (key, here) in present {
            let needed = needs.contains(&key);
            if needed && !here {
                return Err(ProfileError::Missing { kind, key });
            }
            if here && !needed {
                return Err(ProfileError::NotUsed { kind, key });
            }
        }
        let list = |key: &'static str, v: Part<'_>| {
            let v = v.unwrap_or(&[]);
            Points::from_slice(v).ok_or(ProfileError::TooMany {
                key,
                count: v.len(),
            })
        };
        Ok(match kind {
            ProfileKind::Uniform => LeafProfile::Uniform,
            ProfileKind::Tapered => LeafProfile::Tapered {
                width_tip: width_tip.unwrap_or(f64::NAN),
                thickness_tip: thickness_tip.unwrap_or(f64::NAN),
            },
            ProfileKind::Stepped => LeafProfile::Stepped {
                end: list("end", end)?,
                width: list("width", width)?,
                thickness: list("thickness", thickness)?,
            },
            ProfileKind::Table => LeafProfile::Table {
                s: list("s", s)?,
                rigidity: list("rigidity", rigidity)?,
                thickness: list("thickness", thickness)?,
            },
        })
    }

    /// Check the profile against its leaf (`leaf.profile.*` fields; SI units): sizes in the
    /// ranges of `leaf.width` / `leaf.thickness`, thickness below width in every section, lists
    /// of one length, positions increasing and inside the leaf, a table from 0 to `leaf.length`.
    pub fn validate(&self, leaf: &LeafSprings) -> Result<(), ConfigError> {
        let range = |field, value: f64, min, max| {
            if value.is_finite() && value >= min && value <= max {
                Ok(())
            } else {
                Err(ConfigError::OutOfRange {
                    field,
                    value,
                    min,
                    max,
                })
            }
        };
        let rel = |field, value, relation, other, bound| {
            Err(ConfigError::Inconsistent {
                field,
                value,
                relation,
                other,
                bound,
            })
        };
        // The ranges of leaf.width and leaf.thickness (config::FIELDS).
        let (w_min, w_max, t_min, t_max) = (1e-5, 1.0, 1e-6, 0.1);
        let same_len = |field, a: &Points, other, b: &Points| {
            if a.len() == b.len() {
                Ok(())
            } else {
                rel(
                    field,
                    a.len() as f64,
                    "a list as long as",
                    other,
                    b.len() as f64,
                )
            }
        };
        match self {
            LeafProfile::Uniform => Ok(()),
            LeafProfile::Tapered {
                width_tip,
                thickness_tip,
            } => {
                range("leaf.profile.width_tip", *width_tip, w_min, w_max)?;
                range("leaf.profile.thickness_tip", *thickness_tip, t_min, t_max)?;
                if thickness_tip >= width_tip {
                    return rel(
                        "leaf.profile.thickness_tip",
                        *thickness_tip,
                        "<",
                        "leaf.profile.width_tip",
                        *width_tip,
                    );
                }
                Ok(())
            }
            LeafProfile::Stepped {
                end,
                width,
                thickness,
            } => {
                let n = end.len();
                range(
                    "leaf.profile.end (number of steps)",
                    n as f64,
                    1.0,
                    (MAX_PROFILE_POINTS - 1) as f64,
                )?;
                same_len("leaf.profile.width", width, "leaf.profile.end", end)?;
                same_len("leaf.profile.thickness", thickness, "leaf.profile.end", end)?;
                let mut prev = 0.0;
                for k in 0..n {
                    let e = end.as_slice()[k];
                    range("leaf.profile.end", e, 0.0, leaf.length)?;
                    if !(e > prev) {
                        return rel(
                            "leaf.profile.end",
                            e,
                            ">",
                            "the previous end (0 for the first)",
                            prev,
                        );
                    }
                    if !(e < leaf.length) {
                        return rel("leaf.profile.end", e, "<", "leaf.length", leaf.length);
                    }
                    prev = e;
                    let (w, t) = (width.as_slice()[k], thickness.as_slice()[k]);
                    range("leaf.profile.width", w, w_min, w_max)?;
                    range("leaf.profile.thickness", t, t_min, t_max)?;
                    if t >= w {
                        return rel(
                            "leaf.profile.thickness",
                            t,
                            "<",
                            "leaf.profile.width of its step",
                            w,
                        );
                    }
                }
                Ok(())
            }
            LeafProfile::Table {
                s,
                rigidity,
                thickness,
            } => {
                let n = s.len();
                range(
                    "leaf.profile.s (number of nodes)",
                    n as f64,
                    2.0,
                    MAX_PROFILE_POINTS as f64,
                )?;
                same_len("leaf.profile.rigidity", rigidity, "leaf.profile.s", s)?;
                same_len("leaf.profile.thickness", thickness, "leaf.profile.s", s)?;
                let sv = s.as_slice();
                if sv[0] != 0.0 {
                    return rel("leaf.profile.s (first node)", sv[0], "=", "the clamp", 0.0);
                }
                if sv[n - 1] != leaf.length {
                    return rel(
                        "leaf.profile.s (last node)",
                        sv[n - 1],
                        "=",
                        "leaf.length",
                        leaf.length,
                    );
                }
                for k in 0..n {
                    if k > 0 && !(sv[k] > sv[k - 1]) {
                        return rel("leaf.profile.s", sv[k], ">", "the previous node", sv[k - 1]);
                    }
                    range("leaf.profile.rigidity", rigidity.as_slice()[k], 1e-9, 1e6)?;
                    range(
                        "leaf.profile.thickness",
                        thickness.as_slice()[k],
                        t_min,
                        t_max,
                    )?;
                }
                Ok(())
            }
        }
    }

    /// The profile of `leaf` as polynomial pieces (what the solver integrates). `leaf` must be
    /// validated.
    pub fn sections(leaf: &LeafSprings) -> Sections {
        let e = leaf.youngs_modulus;
        let mut out = Sections {
            pieces: [Piece::ZERO; MAX_PROFILE_POINTS + 1],
            n: 0,
            youngs_modulus: e,
            length: leaf.length,
        };
        let mut push = |p: Piece| {
            out.pieces[out.n] = p;
            out.n += 1;
        };
        let section = |s0: f64, s1: f64, w: f64, t: f64| Piece {
            s0,
            s1,
            p0: e * w / 12.0,
            p1: 0.0,
            q0: t,
            q1: 0.0,
            t0: t,
            t1: 0.0,
        };
        let l = leaf.length;
        match &leaf.profile {
            LeafProfile::Uniform => push(section(0.0, l, leaf.width, leaf.thickness)),
            LeafProfile::Tapered {
                width_tip,
                thickness_tip,
            } => {
                let (dw, dt) = (
                    (width_tip - leaf.width) / l,
                    (thickness_tip - leaf.thickness) / l,
                );
                push(Piece {
                    s0: 0.0,
                    s1: l,
                    p0: e * leaf.width / 12.0,
                    p1: e * dw / 12.0,
                    q0: leaf.thickness,
                    q1: dt,
                    t0: leaf.thickness,
                    t1: dt,
                });
            }
            LeafProfile::Stepped {
                end,
                width,
                thickness,
            } => {
                let mut s0 = 0.0;
                for k in 0..end.len() {
                    let s1 = end.as_slice()[k];
                    push(section(
                        s0,
                        s1,
                        width.as_slice()[k],
                        thickness.as_slice()[k],
                    ));
                    s0 = s1;
                }
                push(section(s0, l, leaf.width, leaf.thickness));
            }
            LeafProfile::Table {
                s,
                rigidity,
                thickness,
            } => {
                let (sv, ev, tv) = (s.as_slice(), rigidity.as_slice(), thickness.as_slice());
                for k in 0..sv.len() - 1 {
                    let h = sv[k + 1] - sv[k];
                    push(Piece {
                        s0: sv[k],
                        s1: sv[k + 1],
                        p0: ev[k],
                        p1: (ev[k + 1] - ev[k]) / h,
                        q0: 1.0,
                        q1: 0.0,
                        t0: tv[k],
                        t1: (tv[k + 1] - tv[k]) / h,
                    });
                }
            }
        }
        // Beyond the leaf end (points flagged `RollerOffLeaf`, never valid) the leaf continues
        // with its end section, so that the model stays finite and continuous there.
        let last = out.pieces[out.n - 1];
        let (ei, t) = (last.rigidity(l), last.thickness(l));
        out.pieces[out.n] = Piece {
            s0: l,
            s1: f64::INFINITY,
            p0: ei,
            p1: 0.0,
            q0: 1.0,
            q1: 0.0,
            t0: t,
            t1: 0.0,
        };
        out.n += 1;
        out
    }
}

impl LeafSprings {
    /// Volume of one leaf from its profile, m^3 (uniform: `length width thickness`).
    pub fn volume(&self) -> f64 {
        LeafProfile::sections(self).volume()
    }
}

/// Why `[leaf.profile]` could not be assembled (before its values are validated).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum ProfileError {
    /// The kind needs `key`, which is absent.
    Missing {
        /// The profile kind.
        kind: ProfileKind,
        /// The absent key.
        key: &'static str,
    },
    /// `key` is given but the kind does not use it.
    NotUsed {
        /// The profile kind.
        kind: ProfileKind,
        /// The extra key.
        key: &'static str,
    },
    /// `key` has more than [`MAX_PROFILE_POINTS`] values.
    TooMany {
        /// The list.
        key: &'static str,
        /// How many values were given.
        count: usize,
    },
}

impl core::fmt::Display for ProfileError {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        match *self {
            ProfileError::Missing { kind, key } => write!(
                f,
                "leaf.profile of kind \"{}\" needs leaf.profile.{key}",
                kind.name()
            ),
            ProfileError::NotUsed { kind, key } => write!(
                f,
                "leaf.profile.{key} is not used by kind \"{}\"",
                kind.name()
            ),
            ProfileError::TooMany { key, count } => write!(
                f,
                "leaf.profile.{key} has {count} values; at most {MAX_PROFILE_POINTS} are allowed"
            ),
        }
    }
}

#[cfg(feature = "std")]
impl std::error::Error for ProfileError {}

/// One polynomial piece of a profile on `[s0, s1]`: with `d = s - s0`,
/// `EI = (p0 + p1 d) (q0 + q1 d)^3` (N m^2) and `t = t0 + t1 d` (m). This covers the uniform and
/// stepped sections (`p1 = q1 = 0`), linear tapers of width and thickness, and a table's linear
/// `EI` (`q0 = 1`, `q1 = 0`).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Piece {
    /// Start, m from the clamp.
    pub s0: f64,
    /// End, m (infinite for the continuation beyond the leaf end).
    pub s1: f64,
    /// `EI` factor at `s0` (N m^2 / m^3 unless `q0 = 1`).
    pub p0: f64,
    /// Its slope, per m.
    pub p1: f64,
    /// Cubed factor at `s0` (m, or 1).
    pub q0: f64,
    /// Its slope, per m.
    pub q1: f64,
    /// Thickness at `s0`, m.
    pub t0: f64,
    /// Its slope, 1.
    pub t1: f64,
}

impl Piece {
    const ZERO: Piece = Piece {
        s0: 0.0,
        s1: 0.0,
        p0: 0.0,
        p1: 0.0,
        q0: 0.0,
        q1: 0.0,
        t0: 0.0,
        t1: 0.0,
    };

    /// `EI` at `s` (N m^2).
    #[inline(always)]
    pub fn rigidity(&self, s: f64) -> f64 {
        let d = s - self.s0;
        let q = self.q0 + self.q1 * d;
        (self.p0 + self.p1 * d) * (q * q * q)
    }

    /// `EI` and `d EI / ds` at `s`.
    #[inline(always)]
    pub fn rigidity_slope(&self, s: f64) -> (f64, f64) {
        let d = s - self.s0;
        let (p, q) = (self.p0 + self.p1 * d, self.q0 + self.q1 * d);
        let q2 = q * q;
        (p * q2 * q, self.p1 * q2 * q + 3.0 * p * q2 * self.q1)
    }

    /// Thickness at `s`, m.
    #[inline(always)]
    pub fn thickness(&self, s: f64) -> f64 {
        self.t0 + self.t1 * (s - self.s0)
    }
}

/// A profile as pieces, ending with the continuation beyond the leaf end.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Sections {
    pieces: [Piece; MAX_PROFILE_POINTS + 1],
    n: usize,
    /// Young's modulus, Pa (bending stress `E t kappa / 2`).
    pub youngs_modulus: f64,
    /// Leaf length, m.
    pub length: f64,
}

/// Gauss-Legendre nodes on [-1, 1] (positive half) and weights, 8 points (exact for
/// polynomials of degree 15).
const GL_X: [f64; 4] = [
    0.183_434_642_495_649_8,
    0.525_532_409_916_329,
    0.796_666_477_413_626_7,
    0.960_289_856_497_536_3,
];
const GL_W: [f64; 4] = [
    0.362_683_783_378_362,
    0.313_706_645_877_887_27,
    0.222_381_034_453_374_48,
    0.101_228_536_290_376_26,
];
/// Sub-intervals per piece for [`Sections::compliance`]: 8-point rules on 8 sub-intervals
/// integrate `1/EI` of a 3:1 thickness taper to ~1e-15 (checked against scipy's `quad`).
const GL_SUB: usize = 8;

impl Sections {
    /// The pieces, the last being the continuation beyond the leaf end.
    pub fn pieces(&self) -> &[Piece] {
        &self.pieces[..self.n]
    }

    /// The piece that holds `s` (the first whose end is above `s`; the continuation beyond).
    #[inline]
    pub fn piece_at(&self, s: f64) -> &Piece {
        let p = self.pieces();
        p.iter().find(|p| s < p.s1).unwrap_or(&p[p.len() - 1])
    }

    /// `EI` at `s`, N m^2.
    pub fn rigidity(&self, s: f64) -> f64 {
        self.piece_at(s).rigidity(s)
    }

    /// Thickness at `s`, m.
    pub fn thickness(&self, s: f64) -> f64 {
        self.piece_at(s).thickness(s)
    }

    /// The small-deflection flexibility of the cantilever at `x` (m): `C = int_0^x (x - s)^2 /
    /// EI ds` (m/N: tip deflection per tip force) and `D = int_0^x (x - s) / EI ds` (1/N: tip
    /// slope per tip force; `dC/dx = 2 D`). Uniform: `x^3 / (3 EI)`, `x^2 / (2 EI)`. Composite
    /// Gauss-Legendre on every piece below `x`.
    pub fn compliance(&self, x: f64) -> (f64, f64) {
        let (mut c, mut d) = (0.0, 0.0);
        for p in self.pieces() {
            if p.s0 >= x {
                break;
            }
            let (a, b) = (p.s0, if p.s1 < x { p.s1 } else { x });
            let h = (b - a) / GL_SUB as f64;
            for k in 0..GL_SUB {
                let mid = a + (k as f64 + 0.5) * h;
                for (xi, wi) in GL_X.iter().zip(GL_W) {
                    for s in [mid - 0.5 * h * xi, mid + 0.5 * h * xi] {
                        let w = 0.5 * h * wi / p.rigidity(s);
                        let arm = x - s;
                        c += w * arm * arm;
                        d += w * arm;
                    }
                }
            }
        }
        (c, d)
    }

    /// Volume of one leaf, `int_0^L w t ds` with `w = 12 EI / (E t^3)`, m^3.
    pub fn volume(&self) -> f64 {
        let mut v = 0.0;
        for p in self.pieces() {
            if p.s0 >= self.length {
                break;
            }
            let (a, b) = (p.s0, p.s1);
            let h = (b - a) / GL_SUB as f64;
            for k in 0..GL_SUB {
                let mid = a + (k as f64 + 0.5) * h;
                for (xi, wi) in GL_X.iter().zip(GL_W) {
                    for s in [mid - 0.5 * h * xi, mid + 0.5 * h * xi] {
                        let t = p.thickness(s);
                        v += 0.5 * h * wi * 12.0 * p.rigidity(s) / (self.youngs_modulus * t * t);
                    }
                }
            }
        }
        v
    }
}

#[cfg(feature = "serde")]
mod serde_impl {
    //! `[leaf.profile]` in TOML: `kind` and the keys of that kind (lists as arrays of numbers).
    //! No allocation (the lists have a fixed capacity), so it works without `alloc`.
    use super::{LeafProfile, Points, ProfileKind, MAX_PROFILE_POINTS};
    use serde::de::{self, SeqAccess, Visitor};
    use serde::ser::SerializeSeq;
    use serde::{Deserialize, Deserializer, Serialize, Serializer};

    impl Serialize for Points {
        fn serialize<S: Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
            let mut seq = s.serialize_seq(Some(self.len()))?;
            for v in self.as_slice() {
                seq.serialize_element(v)?;
            }
            seq.end()
        }
    }

    impl<'de> Deserialize<'de> for Points {
        fn deserialize<D: Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
            struct V;
            impl<'de> Visitor<'de> for V {
                type Value = Points;
                fn expecting(&self, f: &mut core::fmt::Formatter) -> core::fmt::Result {
                    write!(f, "a list of at most {MAX_PROFILE_POINTS} numbers")
                }
                fn visit_seq<A: SeqAccess<'de>>(self, mut a: A) -> Result<Points, A::Error> {
                    let mut v = [0.0; MAX_PROFILE_POINTS];
                    let mut n = 0;
                    while let Some(x) = a.next_element::<f64>()? {
                        if n == MAX_PROFILE_POINTS {
                            return Err(de::Error::custom(core::format_args!(
                                "more than {MAX_PROFILE_POINTS} values in a profile list"
                            )));
                        }
                        v[n] = x;
                        n += 1;
                    }
                    Ok(Points::from_slice(&v[..n]).expect("n <= capacity"))
                }
            }
            d.deserialize_seq(V)
        }
    }

    #[derive(Serialize, Deserialize)]
    #[serde(rename_all = "lowercase")]
    enum Kind {
        Uniform,
        Tapered,
        Stepped,
        Table,
    }

    #[derive(Serialize, Deserialize)]
    #[serde(deny_unknown_fields)]
    struct Raw {
        kind: Kind,
        #[serde(default, skip_serializing_if = "Option::is_none")]
        width_tip: Option<f64>,
        #[serde(default, skip_serializing_if = "Option::is_none")]
        thickness_tip: Option<f64>,
        #[serde(default, skip_serializing_if = "Option::is_none")]
        s: Option<Points>,
        #[serde(default, skip_serializing_if = "Option::is_none")]
        rigidity: Option<Points>,
        #[serde(default, skip_serializing_if = "Option::is_none")]
        end: Option<Points>,
        #[serde(default, skip_serializing_if = "Option::is_none")]
        width: Option<Points>,
        #[serde(default, skip_serializing_if = "Option::is_none")]
        thickness: Option<Points>,
    }

    impl Serialize for LeafProfile {
        fn serialize<S: Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
            let mut raw = Raw {
                kind: Kind::Uniform,
                width_tip: None,
                thickness_tip: None,
                end: None,
                width: None,
                thickness: None,
                s: None,
                rigidity: None,
            };
            match *self {
                LeafProfile::Uniform => {}
                LeafProfile::Tapered {
                    width_tip,
                    thickness_tip,
                } => {
                    raw.kind = Kind::Tapered;
                    raw.width_tip = Some(width_tip);
                    raw.thickness_tip = Some(thickness_tip);
                }
                LeafProfile::Stepped {
                    end,
                    width,
                    thickness,
                } => {
                    raw.kind = Kind::Stepped;
                    (raw.end, raw.width, raw.thickness) = (Some(end), Some(width), Some(thickness));
                }
                LeafProfile::Table {
                    s: sv,
                    rigidity,
                    thickness,
                } => {
                    raw.kind = Kind::Table;
                    (raw.s, raw.rigidity, raw.thickness) =
                        (Some(sv), Some(rigidity), Some(thickness));
                }
            }
            raw.serialize(s)
        }
    }

    fn sl(p: &Option<Points>) -> Option<&[f64]> {
        p.as_ref().map(Points::as_slice)
    }

    impl<'de> Deserialize<'de> for LeafProfile {
        fn deserialize<D: Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
            let r = Raw::deserialize(d)?;
            let kind = match r.kind {
                Kind::Uniform => ProfileKind::Uniform,
                Kind::Tapered => ProfileKind::Tapered,
                Kind::Stepped => ProfileKind::Stepped,
                Kind::Table => ProfileKind::Table,
            };
            LeafProfile::from_parts(
                kind,
                r.width_tip,
                r.thickness_tip,
                sl(&r.end),
                sl(&r.width),
                sl(&r.thickness),
                sl(&r.s),
                sl(&r.rigidity),
            )
            .map_err(de::Error::custom)
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::config::ActuatorConfig;

    fn leaf() -> LeafSprings {
        ActuatorConfig::paper_prototype().leaf
    }

    #[test]
    fn uniform_compliance_is_the_closed_form() {
        let l = leaf();
        let sec = LeafProfile::sections(&l);
        let ei = l.youngs_modulus * l.width * l.thickness.powi(3) / 12.0;
        for x in [0.02, 0.05, 0.0899, 0.1, 0.12] {
            let (c, d) = sec.compliance(x);
            assert!((c * 3.0 * ei / x.powi(3) - 1.0).abs() < 1e-14, "{x}: {c}");
            assert!((d * 2.0 * ei / (x * x) - 1.0).abs() < 1e-14, "{x}: {d}");
        }
        let v = sec.volume();
        assert!((v / (l.width * l.thickness * l.length) - 1.0).abs() < 1e-14);
    }

    #[test]
    fn stepped_compliance_is_exact_piecewise() {
        let mut l = leaf();
        l.profile = LeafProfile::from_parts(
            ProfileKind::Stepped,
            None,
            None,
            Some(&[0.03]),
            Some(&[0.009]),
            Some(&[0.002]),
            None,
            None,
        )
        .unwrap();
        l.profile.validate(&l).unwrap();
        let sec = LeafProfile::sections(&l);
        let e = l.youngs_modulus;
        let (ei1, ei2) = (
            e * 0.009 * 0.002f64.powi(3) / 12.0,
            e * 0.009 * 0.0015f64.powi(3) / 12.0,
        );
        let x: f64 = 0.07;
        // int_0^a (x-s)^2 ds = (x^3 - (x-a)^3) / 3.
        let c =
            (x.powi(3) - (x - 0.03f64).powi(3)) / (3.0 * ei1) + (x - 0.03f64).powi(3) / (3.0 * ei2);
        assert!((sec.compliance(x).0 / c - 1.0).abs() < 1e-14);
    }

    #[test]
    fn validation_names_the_field() {
        let mut l = leaf();
        l.profile = LeafProfile::Tapered {
            width_tip: 0.009,
            thickness_tip: 0.02,
        };
        let e = l.profile.validate(&l).unwrap_err();
        assert!(
            std::format!("{e}").contains("leaf.profile.thickness_tip = 0.02"),
            "{e}"
        );
        let p = LeafProfile::from_parts(
            ProfileKind::Table,
            None,
            None,
            None,
            None,
            Some(&[0.0015, 0.001]),
            Some(&[0.0, 0.09]),
            Some(&[0.5, 0.2]),
        )
        .unwrap();
        l.profile = p;
        let e = l.profile.validate(&l).unwrap_err();
        assert!(std::format!("{e}").contains("last node"), "{e}");
        let e = LeafProfile::from_parts(
            ProfileKind::Tapered,
            Some(0.01),
            None,
            None,
            None,
            None,
            None,
            None,
        )
        .unwrap_err();
        assert_eq!(
            std::format!("{e}"),
            "leaf.profile of kind \"tapered\" needs leaf.profile.thickness_tip"
        );
    }
}
