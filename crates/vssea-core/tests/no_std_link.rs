//! Contract: the loop parts build and link without `std` (what a firmware loop embeds).
//!
//! Builds `tests/nostd-consumer`, a `#![no_std]` static library with its own `#[panic_handler]`
//! that looks up a map from static tables and runs the whole loop (`sim::run_into`: sensors, PIDs,
//! simulated hardware, RK4 plant) into a stack buffer, using the core with
//! `default-features = false`. If the loop path pulled in `std`, the
//! build fails on the duplicate `panic_impl` lang item.

#[test]
fn loop_parts_build_without_std() {
    let dir = concat!(env!("CARGO_MANIFEST_DIR"), "/tests/nostd-consumer");
    let target = concat!(env!("CARGO_TARGET_TMPDIR"), "/nostd-consumer");
    let out = std::process::Command::new(env!("CARGO"))
        .args([
            "build",
            "--release",
            "--offline",
            "--quiet",
            "--manifest-path",
        ])
        .arg(format!("{dir}/Cargo.toml"))
        .env("CARGO_TARGET_DIR", target)
        .output()
        .expect("run cargo");
    assert!(
        out.status.success(),
        "no_std consumer failed to build:\n{}",
        String::from_utf8_lossy(&out.stderr)
    );
}
