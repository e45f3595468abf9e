//! The interface every controller the run manager hosts implements (no_std, no allocation):
//! the scenario controller ([`crate::sim::ScenarioController`]: the PIDs of Eqs. 12-14 and
//! the stiffness loop following a scenario's references) and the guided calibration with its
//! roller homing ([`crate::control::calibrate::Calibrator`]).
//!
//! Each tick the manager reads the backend, checks the reading, calls
//! [`LoopController::update`], checks the command and writes it (`read -> safety -> update ->
//! safety -> write`); the controller only maps a reading to a [`ControlStep`].

use crate::control::Commands;
use crate::plant::hardware::Reading;

/// What a controller wants done this tick.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum ControlStep {
    /// Send these currents (A) with this enable flag.
    Send {
        /// Current set-points, A.
        commands: Commands,
        /// Enable flag.
        enable: bool,
    },
    /// Send nothing (the device holds its last command under its watchdog): what the
    /// scenario controller does with a stale reading.
    Hold,
    /// The controller has finished: the run ends with a safe stop.
    Done,
    /// The controller has failed: the run ends with a safe stop; the controller keeps why.
    Failed,
}

/// What the controller computed this tick, for the run log (NaN where it has nothing to say).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ControlLog {
    /// Motor-1 reference (rad, or Nm in torque mode).
    pub reference: f64,
    /// Its rate.
    pub reference_rate: f64,
    /// Motor-2 reference (stiffness Nm/rad, or roller position m).
    pub ref_stiffness: f64,
    /// Roller position reference, m.
    pub ref_x_r: f64,
    /// Motor-1 loop error, rad (paper's sign).
    pub error: f64,
    /// Motor-1 command at the gear output, Nm.
    pub tau_m: f64,
    /// Motor-2 torque command, Nm.
    pub tau_m2: f64,
    /// Controller fault bits ([`Faults`](crate::fault::Faults)).
    pub faults: u32,
}

impl Default for ControlLog {
    fn default() -> Self {
        let nan = f64::NAN;
        ControlLog {
            reference: nan,
            reference_rate: nan,
            ref_stiffness: nan,
            ref_x_r: nan,
            error: nan,
            tau_m: nan,
            tau_m2: nan,
            faults: 0,
        }
    }
}

/// Which of the host's safety checks apply to a controller's run. A calibration runs before
/// the zero offsets are known, so the angles (deflection, roller position) mean nothing yet;
/// speeds, currents, encoder jumps, the device status and the link are checked always.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct SafetyScope {
    /// Check the deflection and roller-position limits.
    pub positions: bool,
}

impl SafetyScope {
    /// Every check.
    pub const ALL: SafetyScope = SafetyScope { positions: true };
    /// Every check but those on calibrated positions.
    pub const UNCALIBRATED: SafetyScope = SafetyScope { positions: false };
}

/// A controller the run manager hosts (see the module docs).
pub trait LoopController {
    /// The control period it was designed for, s.
    fn dt(&self) -> f64;
    /// Ticks the run may take at most: a scenario ends (completed) after exactly this many; a
    /// calibration ends before (done or failed), this is its bound.
    fn max_ticks(&self) -> u64;
    /// Which safety checks apply. Default all.
    fn safety_scope(&self) -> SafetyScope {
        SafetyScope::ALL
    }
    /// One tick: the reading of tick `tick` (`reading.fresh` false: no new sample arrived) ->
    /// what to send; `log` gets what it computed.
    fn update(&mut self, tick: u64, reading: &Reading, log: &mut ControlLog) -> ControlStep;
}
