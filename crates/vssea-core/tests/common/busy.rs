//! The golden-hash scenario, shared by the determinism contract (`golden_hash.rs`) and the
//! runner's bit-for-bit check against `sim::run_into` (`runner.rs`): sensor noise, both PIDs,
//! a stiffness ramp, a load profile and Eq. 1's motor disturbances, on the small deflection
//! spring (tests set the map).

use vssea_core::control::profile::Profile;
use vssea_core::control::Mode;
use vssea_core::plant::dynamics::SpringModel;
use vssea_core::plant::sensors::SensorOptions;
use vssea_core::sim::Scenario;
use vssea_core::ActuatorConfig;

/// The scenario over `duration` seconds.
pub fn busy_scenario(cfg: &ActuatorConfig, duration: f64) -> Scenario<'static> {
    let mut sc = Scenario::new(cfg, Mode::LinkPosition, duration);
    sc.reference = Profile::OneMinusCos {
        offset: 0.0,
        amplitude: 0.3,
        frequency: 1.0,
        start: 0.05,
        cycles: f64::INFINITY,
    };
    sc.stiffness = Profile::Ramp {
        start: 0.0,
        end: 0.4,
        from: 985.0,
        to: 400.0,
    };
    sc.load = Profile::Sine {
        offset: 1.0,
        amplitude: 2.0,
        frequency: 3.0,
        phase: 0.5,
        start: 0.1,
        cycles: f64::INFINITY,
    };
    sc.motor1_disturbance = Profile::Step {
        time: 0.2,
        before: 0.0,
        after: 0.02,
    };
    sc.motor2_disturbance = Profile::Sine {
        offset: 0.0,
        amplitude: 0.01,
        frequency: 5.0,
        phase: 0.0,
        start: 0.0,
        cycles: f64::INFINITY,
    };
    sc.sensors = SensorOptions {
        angle_noise: 0.4,
        current_noise: 0.02,
        seed: 42,
        ..SensorOptions::default()
    };
    sc.plant.spring = SpringModel::SmallDeflection;
    sc
}
