//! scratch
use vssea_core::mechanism::leaf::{LeafContact, LeafSolver};
use vssea_core::mechanism::profile::LeafProfile;
use vssea_core::ActuatorConfig;
fn main() {
    let mut cfg = ActuatorConfig::paper_prototype();
    cfg.leaf.profile = LeafProfile::Tapered {
        width_tip: 0.009,
        thickness_tip: 0.001,
    };
    let s = LeafSolver::new(&cfg.leaf);
    let t = std::time::Instant::now();
    let (mut n, mut it) = (0, 0);
    for i in 0..64 {
        let x = 0.02493 + (0.08989 - 0.02493) * i as f64 / 63.0;
        let mut g: Option<LeafContact> = None;
        for j in 0..256 {
            let q = 0.48 * j as f64 / 255.0;
            let c = s.contact(x, 0.035 * f64::sin(q), g.as_ref()).unwrap();
            it += c.iterations;
            n += 1;
            g = Some(c);
        }
    }
    let e = t.elapsed().as_secs_f64();
    println!(
        "{} us per contact, {} iterations",
        1e6 * e / n as f64,
        it as f64 / n as f64
    );
}
