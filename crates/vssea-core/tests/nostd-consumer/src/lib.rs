//! Firmware-style consumer: a torque map in static tables looked up from a C-callable function,
//! and the whole control loop (controller, simulated hardware, plant) run without std or alloc.
#![no_std]

use core::panic::PanicInfo;
use vssea_core::map::{Grid, MapView, Node};

#[panic_handler]
fn panic(_: &PanicInfo) -> ! {
    loop {}
}

const NX: usize = 4;
const NQ: usize = 4;
/// A tiny linear-spring table (torque = k q, k = 100 Nm/rad): firmware would embed a real map.
static TORQUE: [Node; NX * NQ] = {
    let mut t = [[0.0; 4]; NX * NQ];
    let mut i = 0;
    while i < NX * NQ {
        let q = 0.1 * (i % NQ) as f64;
        t[i] = [100.0 * q, 0.0, 100.0, 0.0];
        i += 1;
    }
    t
};
static ZERO: [Node; NX * NQ] = [[0.0; 4]; NX * NQ];
static SAFE: [f64; NX] = [0.3; NX];

/// Spring torque at `(x_r, q)`, Nm; NaN if the static tables were inconsistent.
#[no_mangle]
pub extern "C" fn vssea_spring_torque(x_r: f64, q: f64) -> f64 {
    let grid = Grid { x_min: 0.02, x_max: 0.09, nx: NX, q_max: 0.3, nq: NQ };
    match MapView::new(grid, 6.4e-4, &TORQUE, &ZERO, &ZERO, &SAFE) {
        Some(view) => view.lookup(x_r, q).torque,
        None => f64::NAN,
    }
}

/// The whole loop without std or alloc: 10 ms of link-position control (paper gains, Eq. 13) on
/// the simulated hardware with the small deflection spring, into a stack buffer. Returns the
/// final link angle (rad), or NaN if the setup was rejected.
#[no_mangle]
pub extern "C" fn vssea_loop_demo() -> f64 {
    use vssea_core::control::Mode;
    use vssea_core::plant::dynamics::SpringModel;
    use vssea_core::control::profile::Profile;
    use vssea_core::sim::{run_into, Channel, Scenario, CHANNELS};
    use vssea_core::ActuatorConfig;

    const TICKS: usize = 10;
    let cfg = ActuatorConfig::paper_prototype();
    let mut sc = Scenario::new(&cfg, Mode::LinkPosition, TICKS as f64 * 1e-3);
    sc.plant.spring = SpringModel::SmallDeflection;
    sc.reference = Profile::Constant(0.1);
    let mut out = [0.0f64; 64 * TICKS];
    if CHANNELS.len() > 64 {
        return f64::NAN;
    }
    match run_into(&cfg, None, &sc, &mut out) {
        Ok(_) => out[Channel::LinkAngle as usize * TICKS + TICKS - 1],
        Err(_) => f64::NAN,
    }
}
