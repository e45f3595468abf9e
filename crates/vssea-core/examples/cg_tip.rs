//! Instruction-count harness (callgrind): N tip_load and roller_contact solves.
fn main() {
    let n: u64 = std::env::args()
        .nth(1)
        .and_then(|s| s.parse().ok())
        .unwrap_or(100000);
    let mut s = 0.0;
    for k in 0..n {
        let a = 0.1 + 19.9 * ((k * 7919) % 1000) as f64 / 1000.0;
        let b = 0.3 * ((k * 104729) % 1000) as f64 / 1000.0;
        s += vssea_core::mechanism::elastica::tip_load(a, b).unwrap().y;
    }
    println!("{s}");
}
