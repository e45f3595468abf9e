//! The mechanism model: the leaf as an elastica ([`elastica`], closed form in Carlson's
//! integrals, [`carlson`]) and the variable stiffness mechanism built on it ([`vsam`]: the
//! paper's small deflection model, Eqs. 8, 9 and 11, and the large deflection model with the
//! roller contact).

pub mod carlson;
pub mod elastica;
pub mod leaf;
pub mod profile;
pub mod vsam;
