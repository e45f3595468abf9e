//! The hardware side of the loop: `read -> update -> write` (as ros2_control splits hardware
//! from controllers, so the same loop runs on a simulation, a device or a firmware target).
//!
//! A [`Hardware`] gives sensor samples and takes motor commands; controllers never see the
//! plant. [`SimulatedHardware`] wraps the [`Plant`] and the [`SensorModel`] so that the same
//! loop runs in tests, simulations and the firmware example; a driver for the real actuator
//! implements the same trait.
//!
//! Timing: `read()` samples at the current tick `k` (`t = k dt`); `write()` applies the
//! commands over `[t_k, t_k+1]` (for the simulation: integrates the plant one tick) and
//! advances to tick `k + 1`.
//!
//! [`Backend`] is the richer interface the run manager drives (a scenario's controller, the calibration): a
//! reading comes with the device status and whether it is a new sample, writes carry the
//! enable flag, both can fail with a [`BackendError`], and [`Backend::safe_stop`] zeroes the
//! currents. It is implemented for [`SimulatedHardware`], for the UDP device
//! (`link::host::UdpHardware`) and, through [`HardwareBackend`], for any plain [`Hardware`]. A user
//! driver (the Python bindings wrap one) implements it directly.

use crate::control::profile::Profile;
use crate::control::Commands;
use crate::link::protocol::DeviceStatus;
use crate::plant::dynamics::{Inputs, Plant, StepReport};
use crate::plant::sensors::{SensorModel, Sensors};
use core::fmt;

/// An actuator the loop can drive.
pub trait Hardware {
    /// Sample every sensor at the current tick.
    fn read(&mut self) -> Sensors;
    /// Apply the motor commands until the next tick.
    fn write(&mut self, commands: &Commands);
}

/// The plant and its sensors behind the [`Hardware`] trait, with the external load torque
/// `tau_l` (Nm, Eq. 1's link load) and Eq. 1's motor disturbances `tau_m1^dis`, `tau_m2^dis`
/// (Nm, [`SimulatedHardware::with_disturbances`]) as time profiles evaluated once per tick.
#[derive(Clone, Debug)]
pub struct SimulatedHardware<'a> {
    plant: Plant<'a>,
    sensors: SensorModel,
    load: Profile<'a>,
    disturbances: [Profile<'a>; 2],
    last: StepReport,
    last_load: f64,
    last_disturbances: [f64; 2],
    encoder_offset: [i64; 3],
    enabled: bool,
    stopped: bool,
    wire: bool,
}

/// A current at the wire protocol's precision: f32, within its sanity bound.
#[inline]
fn wire_amps(i: f64) -> f64 {
    let b = crate::link::protocol::CURRENT_BOUND;
    f64::from((i as f32).clamp(-b, b))
}

impl<'a> SimulatedHardware<'a> {
    /// Wrap a plant (already in its initial state) and a sensor model.
    pub fn new(plant: Plant<'a>, sensors: SensorModel, load: Profile<'a>) -> Self {
        SimulatedHardware {
            plant,
            sensors,
            load,
            disturbances: [Profile::Constant(0.0); 2],
            last: StepReport::default(),
            last_load: 0.0,
            last_disturbances: [0.0; 2],
            encoder_offset: [0; 3],
            enabled: false,
            stopped: false,
            wire: false,
        }
    }

    /// Round the current set-points and the measured currents as the wire protocol does
    /// (f32, at most `CURRENT_BOUND`), so this in-process actuator behaves exactly like the
    /// same simulation behind the protocol (the device emulator with a nominal calibration).
    /// Default off.
    pub fn with_wire_precision(mut self, on: bool) -> Self {
        self.wire = on;
        self
    }

    /// Raw counts read at zero angle `[motor 1, link, motor 2]`: an incremental encoder counts
    /// from where it was powered up, so a real device needs its zero offsets calibrated. The
    /// offset is added to [`Sensors::counts`] only (what crosses the wire, and what the
    /// calibration reads); the angle fields stay the model's, as a calibrated decoder gives.
    /// Default zero.
    pub fn with_encoder_offset(mut self, offset: [i64; 3]) -> Self {
        self.encoder_offset = offset;
        self
    }

    /// Eq. 1's disturbance torques `[tau_m1^dis, tau_m2^dis]` as profiles (Nm at the motor
    /// shafts; they enter Eq. 1 as `-tau^dis`). Default zero.
    pub fn with_disturbances(mut self, disturbances: [Profile<'a>; 2]) -> Self {
        self.disturbances = disturbances;
        self
    }

    /// The simulated plant (for recording the truth; a controller must not look).
    pub fn plant(&self) -> &Plant<'a> {
        &self.plant
    }

    /// Mutable access to the plant (set-up and tests).
    pub fn plant_mut(&mut self) -> &mut Plant<'a> {
        &mut self.plant
    }

    /// What the last `write()` did: driver output currents and faults.
    pub fn last_step(&self) -> &StepReport {
        &self.last
    }

    /// The load torque applied by the last `write()`, Nm.
    pub fn last_load(&self) -> f64 {
        self.last_load
    }

    /// The disturbance torques `[tau_m1^dis, tau_m2^dis]` applied by the last `write()`, Nm.
    pub fn last_disturbances(&self) -> [f64; 2] {
        self.last_disturbances
    }

    /// The load torque at the current tick, Nm.
    #[inline]
    pub fn load_now(&self) -> f64 {
        self.load.at(self.plant.tick(), self.plant.dt()).value
    }
}

impl Hardware for SimulatedHardware<'_> {
    #[inline]
    fn read(&mut self) -> Sensors {
        let mut s = self.sensors.sample(
            self.plant.tick(),
            self.plant.state(),
            self.last.end_currents,
        );
        for (c, o) in s.counts.iter_mut().zip(self.encoder_offset) {
            *c = c.wrapping_add(o);
        }
        if self.wire {
            s.i_m1 = wire_amps(s.i_m1);
            s.i_m2 = wire_amps(s.i_m2);
        }
        s
    }

    #[inline]
    fn write(&mut self, commands: &Commands) {
        let load = self.load_now();
        self.last_load = load;
        let i = if self.wire {
            [wire_amps(commands.i_m1), wire_amps(commands.i_m2)]
        } else {
            [commands.i_m1, commands.i_m2]
        };
        let (tick, dt) = (self.plant.tick(), self.plant.dt());
        let inputs = Inputs {
            load,
            motor1_disturbance: self.disturbances[0].at(tick, dt).value,
            motor2_disturbance: self.disturbances[1].at(tick, dt).value,
        };
        self.last_disturbances = [inputs.motor1_disturbance, inputs.motor2_disturbance];
        self.last = self.plant.step_with(i, &inputs);
    }
}

/// One reading from a [`Backend`].
#[derive(Clone, Copy, Debug, PartialEq, Default)]
pub struct Reading {
    /// The sensors, in loop units (the raw counts are in `sensors.counts`).
    pub sensors: Sensors,
    /// The device status ([`DeviceStatus`] bits).
    pub status: DeviceStatus,
    /// Whether this is a new sample. `false`: none arrived in time, `sensors` repeat the last
    /// one (the manager then sends nothing and the safety monitor counts a stale reading).
    pub fresh: bool,
}

/// Why a backend could not read or write.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum BackendError {
    /// A socket or OS error (`os_error`: the raw OS error code, -1 if unknown).
    Link {
        /// Raw OS error code, -1 if none.
        os_error: i32,
    },
    /// A user driver failed; `code` is the driver's own (the Python bindings keep the
    /// exception and report it).
    Driver {
        /// Driver-defined code.
        code: i32,
    },
    /// The backend is not ready: `what` says what is missing.
    NotReady {
        /// What is missing, in plain words.
        what: &'static str,
    },
}

impl fmt::Display for BackendError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match *self {
            BackendError::Link { os_error } => {
                write!(f, "the link to the device failed (OS error {os_error})")
            }
            BackendError::Driver { code } => write!(f, "the hardware driver failed (code {code})"),
            BackendError::NotReady { what } => write!(f, "the backend is not ready: {what}"),
        }
    }
}

#[cfg(feature = "std")]
impl std::error::Error for BackendError {}

/// Which clocks a [`Backend`] can run under (the run manager refuses a mismatch before
/// anything is sent).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum BackendTiming {
    /// Any clock: the backend does what it is asked when it is asked (the simulated actuator,
    /// a user driver).
    Any,
    /// The backend has its own clock in real time (a device on the wall clock): only the
    /// wall clock follows it.
    OwnClock,
    /// The backend is stepped in virtual time (a device on the stepped link clock): only the
    /// stepped clock.
    Stepped,
}

/// What the run manager drives (a scenario's controller, the calibration): `read -> update -> write` with the
/// device status, the enable flag, errors and a safe stop. Object safe. Its methods are named
/// apart from [`Hardware`]'s (`sample`, `apply`) so that both traits can be in scope.
pub trait Backend {
    /// Which clocks this backend runs under. Default [`BackendTiming::Any`].
    fn timing(&self) -> BackendTiming {
        BackendTiming::Any
    }

    /// Called once before the clock starts (the UDP device waits for the device's first
    /// frame, so that the host's deadlines fall just after the device's sends). Default: ready.
    fn prepare(&mut self) -> Result<(), BackendError> {
        Ok(())
    }

    /// When the sample for the first tick arrived, if the backend has its own clock (a
    /// device that sends on its own period). The manager then schedules tick `k` at
    /// `epoch - lead + k dt`, so that each read starts just before the device's frame
    /// arrives. The manager reads it again every tick, so a backend may refine it as frames
    /// arrive (the UDP link follows the device's clock that way). Default `None`: the
    /// runner's clock starts after `prepare`.
    #[cfg(feature = "std")]
    fn epoch(&self) -> Option<std::time::Instant> {
        None
    }

    /// Sample every sensor for control tick `tick` (once per executed tick; ticks increase,
    /// gaps are deadlines the manager skipped).
    fn sample(&mut self, tick: u64) -> Result<Reading, BackendError>;

    /// Apply the current set-points (A) with the drivers enabled (`enable`), or zero current
    /// with the drivers disabled (`!enable`; the set-points are then ignored).
    fn apply(&mut self, commands: &Commands, enable: bool) -> Result<(), BackendError>;

    /// Safe stop: zero current, drivers disabled, from now on. Best effort: never fails, may
    /// be called more than once.
    fn safe_stop(&mut self);

    /// After [`safe_stop`](Backend::safe_stop): whether the device confirmed its drivers
    /// disabled (`None`: this backend cannot say, or no safe stop yet).
    fn stop_confirmed(&self) -> Option<bool> {
        None
    }
}

impl Backend for SimulatedHardware<'_> {
    /// The simulated actuator in virtual time: each `write` advances the plant one `dt`, so
    /// a tick the manager skips does not advance it (the reading is always fresh).
    fn sample(&mut self, _tick: u64) -> Result<Reading, BackendError> {
        let status = DeviceStatus::NONE.with(DeviceStatus::ENABLED, self.enabled);
        Ok(Reading {
            sensors: Hardware::read(self),
            status,
            fresh: true,
        })
    }

    fn apply(&mut self, commands: &Commands, enable: bool) -> Result<(), BackendError> {
        self.enabled = enable;
        self.stopped = false;
        let c = if enable {
            *commands
        } else {
            Commands::default()
        };
        Hardware::write(self, &c);
        Ok(())
    }

    /// Disables the drivers; the plant is not stepped (the zero current acts over the next
    /// tick, if any is run).
    fn safe_stop(&mut self) {
        self.enabled = false;
        self.stopped = true;
    }
}

impl SimulatedHardware<'_> {
    /// Whether the last [`Backend`] call was a safe stop (and no `apply` followed).
    pub fn is_stopped(&self) -> bool {
        self.stopped
    }
}

/// Any plain [`Hardware`] as a [`Backend`]: readings are always fresh, the status is
/// [`DeviceStatus::ENABLED`] after an enabling `apply`, a disabling one sends zero current,
/// and [`safe_stop`](Backend::safe_stop) writes zero current.
#[derive(Clone, Debug)]
pub struct HardwareBackend<H> {
    /// The wrapped hardware.
    pub hardware: H,
    enabled: bool,
}

impl<H: Hardware> HardwareBackend<H> {
    /// Wrap `hardware` (disabled).
    pub fn new(hardware: H) -> Self {
        HardwareBackend {
            hardware,
            enabled: false,
        }
    }
}

impl<H: Hardware> Backend for HardwareBackend<H> {
    fn sample(&mut self, _tick: u64) -> Result<Reading, BackendError> {
        Ok(Reading {
            sensors: self.hardware.read(),
            status: DeviceStatus::NONE.with(DeviceStatus::ENABLED, self.enabled),
            fresh: true,
        })
    }

    fn apply(&mut self, commands: &Commands, enable: bool) -> Result<(), BackendError> {
        self.enabled = enable;
        let c = if enable {
            *commands
        } else {
            Commands::default()
        };
        self.hardware.write(&c);
        Ok(())
    }

    fn safe_stop(&mut self) {
        self.enabled = false;
        self.hardware.write(&Commands::default());
    }
}
