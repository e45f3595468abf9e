//! Sensors as the controller sees them: quantized encoder angles sampled at the control tick,
//! estimated velocities, driver currents; optional noise from a seeded generator.
//!
//! - Encoders: `ppr * quadrature` counts per revolution (x4: 4000 on each motor, 40000 on the
//!   link for the paper's 1000 / 10000 ppr), from `config.encoders`. A count is
//!   `floor(angle * counts_per_rad)`: an incremental counter started at angle 0. Motor 1's
//!   encoder is on the motor shaft, so the gear angle resolves `2 pi / (4000 N)`.
//! - Velocity: backward difference of the quantized angle over one tick, then a first-order
//!   low-pass `v += alpha (v_raw - v)`, `alpha = 1 - exp(-2 pi f_c dt)`. The first sample
//!   reads 0. The deflection rate is the difference of the link and gear estimates (the
//!   filter is linear, so this equals filtering the difference).
//! - Noise (off by default): Gaussian jitter of the angle before quantization, in counts
//!   (edge jitter), and Gaussian noise on the measured currents, in A. The generator is PCG32
//!   (`oorandom`) seeded once: the same seed gives the same bits.

use crate::config::ActuatorConfig;
use crate::fault::{check, SetupError};
use crate::plant::dynamics::State;
use core::f64::consts::TAU;
use libm::{cos, exp, log, sqrt};

/// Sensor model options.
#[derive(Clone, Copy, Debug, PartialEq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
pub struct SensorOptions {
    /// Cut-off of the velocity low-pass, Hz; `f64::INFINITY` for the raw backward difference.
    /// Default 50 Hz (see `docs/dynamics.md`, "velocity estimator").
    pub velocity_cutoff: f64,
    /// Standard deviation of the angle jitter before quantization, counts. Default 0.
    pub angle_noise: f64,
    /// Standard deviation of the current measurement noise, A. Default 0.
    pub current_noise: f64,
    /// Seed of the noise generator.
    pub seed: u64,
}

impl Default for SensorOptions {
    fn default() -> Self {
        SensorOptions {
            velocity_cutoff: 50.0,
            angle_noise: 0.0,
            current_noise: 0.0,
            seed: 0,
        }
    }
}

/// One sample of every sensor, taken at a control tick. Angles in rad, speeds in rad/s.
#[derive(Clone, Copy, Debug, PartialEq, Default)]
pub struct Sensors {
    /// Control tick of the sample (`t = tick * dt`).
    pub tick: u64,
    /// Raw encoder counts `[motor 1, link, motor 2]`.
    pub counts: [i64; 3],
    /// Gear angle `q_g`, from the motor-1 encoder divided by `N`.
    pub q_g: f64,
    /// Link angle `q_l`.
    pub q_l: f64,
    /// Motor-2 angle `q_m2`.
    pub q_m2: f64,
    /// Roller position `eta q_m2`, m.
    pub x_r: f64,
    /// Deflection `q_l - q_g`.
    pub deflection: f64,
    /// Estimated gear speed.
    pub w_g: f64,
    /// Estimated link speed.
    pub w_l: f64,
    /// Estimated motor-2 speed.
    pub w_m2: f64,
    /// Estimated deflection rate.
    pub deflection_rate: f64,
    /// Measured motor-1 current, A.
    pub i_m1: f64,
    /// Measured motor-2 current, A.
    pub i_m2: f64,
}

/// The sensor model: quantizers, velocity estimators and the noise generator.
#[derive(Clone, Debug)]
pub struct SensorModel {
    counts_per_rad: [f64; 3],
    rad_per_count: [f64; 3],
    inv_n: f64,
    eta: f64,
    velocity: VelocityEstimator,
    opts: SensorOptions,
    rng: oorandom::Rand32,
}

/// The velocity estimator of the three encoder channels: backward difference of the sampled
/// angles through a first-order low-pass (`alpha = 1 - exp(-2 pi f_c dt)`, 1 for an infinite
/// cut-off). Shared by the simulated sensors and the protocol's `SensorDecoder`, so both read
/// the same speeds from the same counts.
#[derive(Clone, Copy, Debug)]
pub struct VelocityEstimator {
    alpha: f64,
    inv_dt: f64,
    prev: [f64; 3],
    vel: [f64; 3],
    started: bool,
}

impl VelocityEstimator {
    /// Cut-off `velocity_cutoff` (Hz, `> 0`, infinite for the raw difference) at period `dt` (s).
    pub fn new(velocity_cutoff: f64, dt: f64) -> Result<Self, SetupError> {
        check("sensors.dt", dt, 1e-6, 1.0)?;
        if velocity_cutoff.is_nan() || velocity_cutoff <= 0.0 {
            return Err(SetupError::OutOfRange {
                name: "sensors.velocity_cutoff",
                value: velocity_cutoff,
                min: 0.0,
                max: f64::INFINITY,
            });
        }
        let alpha = if velocity_cutoff.is_infinite() {
            1.0
        } else {
            1.0 - exp(-TAU * velocity_cutoff * dt)
        };
        Ok(VelocityEstimator {
            alpha,
            inv_dt: 1.0 / dt,
            prev: [0.0; 3],
            vel: [0.0; 3],
            started: false,
        })
    }

    /// Feed this tick's angles (rad); returns the speed estimates (rad/s; 0 on the first sample).
    #[inline]
    pub fn update(&mut self, angle: [f64; 3]) -> [f64; 3] {
        if self.started {
            for ((v, a), p) in self.vel.iter_mut().zip(angle).zip(self.prev) {
                *v += self.alpha * ((a - p) * self.inv_dt - *v);
            }
        } else {
            self.started = true;
        }
        self.prev = angle;
        self.vel
    }

    /// Forget the history (the next sample reads speed 0).
    pub fn reset(&mut self) {
        self.started = false;
        self.vel = [0.0; 3];
    }

    /// The filter gain `alpha`.
    pub fn gain(&self) -> f64 {
        self.alpha
    }
}

impl Sensors {
    /// Assemble a reading from the shaft angles `[motor 1, link, motor 2]` (rad), their speed
    /// estimates, the gear reduction `1 / N` and ball-screw `eta` (m/rad), and the currents (A).
    #[inline]
    pub fn from_shafts(
        tick: u64,
        counts: [i64; 3],
        angle: [f64; 3],
        vel: [f64; 3],
        inv_n: f64,
        eta: f64,
        i: [f64; 2],
    ) -> Self {
        let q_g = angle[0] * inv_n;
        let w_g = vel[0] * inv_n;
        Sensors {
            tick,
            counts,
            q_g,
            q_l: angle[1],
            q_m2: angle[2],
            x_r: eta * angle[2],
            deflection: angle[1] - q_g,
            w_g,
            w_l: vel[1],
            w_m2: vel[2],
            deflection_rate: vel[1] - w_g,
            i_m1: i[0],
            i_m2: i[1],
        }
    }
}

impl SensorModel {
    /// Set up the sensors of `config` for a control period `dt` (s).
    pub fn new(config: &ActuatorConfig, opts: &SensorOptions, dt: f64) -> Result<Self, SetupError> {
        config.validate()?;
        let velocity = VelocityEstimator::new(opts.velocity_cutoff, dt)?;
        check("sensors.angle_noise", opts.angle_noise, 0.0, 1e6)?;
        check("sensors.current_noise", opts.current_noise, 0.0, 1e6)?;
        let e = &config.encoders;
        let cpr = |ppr: u32| (ppr as f64 * e.quadrature as f64) / TAU;
        let counts_per_rad = [cpr(e.motor1_ppr), cpr(e.link_ppr), cpr(e.motor2_ppr)];
        Ok(SensorModel {
            counts_per_rad,
            rad_per_count: counts_per_rad.map(|c| 1.0 / c),
            inv_n: 1.0 / config.gear.ratio,
            eta: config.eta(),
            velocity,
            opts: *opts,
            rng: oorandom::Rand32::new(opts.seed),
        })
    }

    /// Forget the velocity history and reseed the noise (the next sample reads speed 0).
    pub fn reset(&mut self) {
        self.velocity.reset();
        self.rng = oorandom::Rand32::new(self.opts.seed);
    }

    /// The filter gain `alpha` of the velocity estimators.
    pub fn velocity_filter_gain(&self) -> f64 {
        self.velocity.gain()
    }

    /// Resolution of `[motor 1 (motor shaft), link, motor 2]`, rad per count.
    pub fn resolution(&self) -> [f64; 3] {
        self.rad_per_count
    }

    /// A standard normal deviate (Box-Muller on two 53-bit uniforms; the second is dropped).
    fn normal(&mut self) -> f64 {
        let mut u = || {
            let hi = (self.rng.rand_u32() >> 5) as u64;
            let lo = (self.rng.rand_u32() >> 6) as u64;
            ((hi << 26 | lo) as f64 + 0.5) * (1.0 / (1u64 << 53) as f64)
        };
        let (u1, u2) = (u(), u());
        sqrt(-2.0 * log(u1)) * cos(TAU * u2)
    }

    /// Sample every sensor at `tick` for the plant state and the driver output currents (A).
    #[inline]
    pub fn sample(&mut self, tick: u64, state: &State, currents: [f64; 2]) -> Sensors {
        let truth = [state.q_m1, state.q_l, state.q_m2];
        let mut counts = [0i64; 3];
        let mut angle = [0.0; 3];
        for c in 0..3 {
            let mut x = truth[c] * self.counts_per_rad[c];
            if self.opts.angle_noise > 0.0 {
                x += self.opts.angle_noise * self.normal();
            }
            // floor() without a libm call: truncate, then step down for negative fractions.
            let t = x as i64;
            let n = t - i64::from((t as f64) > x);
            counts[c] = n;
            angle[c] = n as f64 * self.rad_per_count[c];
        }
        let vel = self.velocity.update(angle);
        let mut i = currents;
        if self.opts.current_noise > 0.0 {
            for v in &mut i {
                *v += self.opts.current_noise * self.normal();
            }
        }
        Sensors::from_shafts(tick, counts, angle, vel, self.inv_n, self.eta, i)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn quantization_is_x4_floor() {
        let cfg = ActuatorConfig::paper_prototype();
        let mut s = SensorModel::new(&cfg, &SensorOptions::default(), 1e-3).unwrap();
        let res = s.resolution();
        assert!((res[0] - TAU / 4000.0).abs() < 1e-15 && (res[1] - TAU / 40000.0).abs() < 1e-15);
        let st = State {
            q_m1: 2.5 * res[0],
            q_l: -0.5 * res[1],
            q_m2: 0.0,
            ..State::default()
        };
        let r = s.sample(0, &st, [1.0, 2.0]);
        assert_eq!(r.counts, [2, -1, 0]);
        assert_eq!(r.q_g, 2.0 * res[0] / cfg.gear.ratio);
        assert_eq!((r.i_m1, r.i_m2), (1.0, 2.0));
        assert_eq!((r.w_g, r.w_l), (0.0, 0.0));
    }

    #[test]
    fn velocity_estimate_converges_to_a_ramp_slope() {
        let cfg = ActuatorConfig::paper_prototype();
        let dt = 1e-3;
        let mut s = SensorModel::new(&cfg, &SensorOptions::default(), dt).unwrap();
        let mut last = Sensors::default();
        for k in 0..500u64 {
            let t = k as f64 * dt;
            let st = State {
                q_m1: 100.0 * 0.7 * t,
                q_l: 0.7 * t,
                q_m2: 30.0 * t,
                ..State::default()
            };
            last = s.sample(k, &st, [0.0; 2]);
        }
        assert!((last.w_g - 0.7).abs() < 0.02, "{}", last.w_g);
        assert!((last.w_l - 0.7).abs() < 0.02, "{}", last.w_l);
        assert!((last.w_m2 - 30.0).abs() < 0.5, "{}", last.w_m2);
        assert!(last.deflection_rate.abs() < 0.03);
    }

    #[test]
    fn noise_is_seeded_and_deterministic() {
        let cfg = ActuatorConfig::paper_prototype();
        let opts = SensorOptions {
            angle_noise: 0.5,
            current_noise: 0.01,
            seed: 7,
            ..SensorOptions::default()
        };
        let run = |opts: SensorOptions| {
            let mut s = SensorModel::new(&cfg, &opts, 1e-3).unwrap();
            let mut acc = [0.0; 2];
            let mut sq = 0.0;
            for k in 0..4000u64 {
                let r = s.sample(k, &State::default(), [0.0; 2]);
                acc[0] += r.i_m1;
                acc[1] += r.counts[1] as f64;
                sq += r.i_m1 * r.i_m1;
            }
            (acc, sq / 4000.0)
        };
        let (a, var) = run(opts);
        assert_eq!(run(opts), (a, var));
        assert!((sqrt(var) - 0.01).abs() < 0.001, "{}", sqrt(var));
        assert_ne!(run(SensorOptions { seed: 8, ..opts }).0, a);
    }
}
