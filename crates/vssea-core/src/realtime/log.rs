//! The run log (feature `std`): one row of [`RUN_CHANNELS`] per scheduled tick, written into
//! the caller's channel-major buffer, the [`FaultLog`] built as the rows are written, and the
//! timing statistics of a finished run.

use crate::control::{Commands, ControlLog};
use crate::fault::FAULT_NAMES;
use crate::plant::hardware::{BackendError, Reading};
use crate::realtime::safety::SafetyFault;
use core::fmt;
use std::vec::Vec;

macro_rules! run_channels {
    ($( $field:ident = $name:literal $(, $unit:literal, $doc:literal)?; )*) => {
        /// One row of the run log: a field per [`RUN_CHANNELS`] entry, in order (each field's
        /// unit and description are its entry's).
        #[derive(Clone, Copy, Debug, PartialEq, Default)]
        pub struct TickRow {
            $( #[doc = concat!("`", $name, "`: see [`RUN_CHANNELS`].")] pub $field: f64, )*
        }

        /// Every run-log channel, in buffer order: `(name, unit, description)`. The channels the
        /// run log shares with the simulation (`sim::CHANNELS`) take their unit and description
        /// from there: one description per name.
        pub const RUN_CHANNELS: &[(&str, &str, &str)] = &[
            $( run_channels!(@entry $name $(, $unit, $doc)?), )*
        ];

        impl TickRow {
            /// The values in [`RUN_CHANNELS`] order.
            #[inline]
            pub fn values(&self) -> [f64; RUN_CHANNEL_COUNT] {
                [ $( self.$field, )* ]
            }

            /// A row from values in [`RUN_CHANNELS`] order.
            pub fn from_values(v: [f64; RUN_CHANNEL_COUNT]) -> TickRow {
                let [ $( $field, )* ] = v;
                TickRow { $( $field, )* }
            }
        }
    };
    (@entry $name:literal, $unit:literal, $doc:literal) => {
        ($name, $unit, $doc)
    };
    (@entry $name:literal) => {
        (
            $name,
            crate::sim::channel_info($name).0,
            crate::sim::channel_info($name).1,
        )
    };
}

/// Number of run-log channels.
pub const RUN_CHANNEL_COUNT: usize = 42;

run_channels! {
    tick = "tick", "1", "Scheduled tick k";
    t = "t";
    t_start = "t_start", "s", "Actual start of the tick on the run's clock since the first deadline (NaN if missed)";
    period = "period", "s", "Time since the previous executed tick's start (NaN for the first)";
    lateness = "lateness", "s", "Start minus deadline (0 on the stepped clock)";
    compute = "compute", "s", "Safety checks and controller update (0 on the stepped clock)";
    read_io = "read_io", "s", "Time in the backend's sample() (0 on the stepped clock)";
    write_io = "write_io", "s", "Time in the backend's apply() or safe_stop() (0 on the stepped clock)";
    overrun = "overrun", "0/1", "The tick ended after the next deadline";
    missed = "missed", "0/1", "The deadline was skipped (the row's data is NaN)";
    missed_total = "missed_total", "1", "Missed deadlines so far";
    fresh = "fresh", "0/1", "The reading was a new sample";
    sample_tick = "sample_tick", "1", "The reading's sample index on the backend's clock: the device's periods since its first frame taken (a step over 1 from the last reading: the device ran periods the host did not see), the tick for the simulated actuator; NaN if missed";
    meas_q_g = "meas_q_g";
    meas_q_l = "meas_q_l";
    meas_q_m2 = "meas_q_m2";
    meas_x_r = "meas_x_r", "m", "Roller position eta q_m2 from the motor-2 encoder";
    meas_deflection = "meas_deflection";
    est_w_g = "est_w_g";
    est_w_l = "est_w_l";
    est_w_m2 = "est_w_m2";
    est_deflection_rate = "est_deflection_rate";
    meas_i_m1 = "meas_i_m1";
    meas_i_m2 = "meas_i_m2";
    counts_m1 = "counts_m1", "counts", "Raw motor-1 encoder counts";
    counts_l = "counts_l", "counts", "Raw link encoder counts";
    counts_m2 = "counts_m2", "counts", "Raw motor-2 encoder counts";
    reference = "ref";
    reference_rate = "ref_rate";
    ref_stiffness = "ref_stiffness";
    ref_x_r = "ref_x_r";
    error = "error";
    tau_m = "tau_m";
    tau_m2 = "tau_m2";
    i_m1_cmd = "i_m1_cmd";
    i_m2_cmd = "i_m2_cmd";
    enabled = "enabled", "0/1", "The drivers were enabled by what was sent (NaN if nothing was sent)";
    device_status = "device_status", "bits", "Device status bits of the reading (protocol::DeviceStatus)";
    faults = "faults";
    safety_fault = "safety_fault", "code", "Safety fault code (safety::FAULTS; 0: none)";
    overruns_in_row = "overruns_in_row", "1", "Consecutive overrun or missed ticks up to this one";
    stale_in_row = "stale_in_row", "1", "Consecutive stale readings up to this one";
}

const _: () = assert!(RUN_CHANNELS.len() == RUN_CHANNEL_COUNT);

/// Index of channel `name` in [`RUN_CHANNELS`].
pub fn channel_index(name: &str) -> Option<usize> {
    RUN_CHANNELS.iter().position(|c| c.0 == name)
}

impl TickRow {
    /// The row of a skipped deadline: the schedule's fields, NaN data.
    pub(crate) fn missed(k: u64, dt: f64, missed_total: usize, late_in_row: u32) -> TickRow {
        let nan = f64::NAN;
        let mut row = TickRow {
            tick: k as f64,
            t: k as f64 * dt,
            overrun: 0.0,
            missed: 1.0,
            missed_total: missed_total as f64,
            fresh: 0.0,
            safety_fault: 0.0,
            overruns_in_row: f64::from(late_in_row),
            ..TickRow::default()
        };
        for v in [
            &mut row.t_start,
            &mut row.period,
            &mut row.lateness,
            &mut row.compute,
            &mut row.read_io,
            &mut row.write_io,
        ] {
            *v = nan;
        }
        row.fill_reading(None);
        row.fill_control(&ControlLog::default(), None, false);
        row.device_status = nan;
        row.faults = nan;
        row.stale_in_row = nan;
        row
    }

    pub(crate) fn fill_reading(&mut self, r: Option<&Reading>) {
        let nan = f64::NAN;
        match r {
            Some(r) => {
                let s = &r.sensors;
                self.fresh = f64::from(u8::from(r.fresh));
                self.sample_tick = s.tick as f64;
                self.meas_q_g = s.q_g;
                self.meas_q_l = s.q_l;
                self.meas_q_m2 = s.q_m2;
                self.meas_x_r = s.x_r;
                self.meas_deflection = s.deflection;
                self.est_w_g = s.w_g;
                self.est_w_l = s.w_l;
                self.est_w_m2 = s.w_m2;
                self.est_deflection_rate = s.deflection_rate;
                self.meas_i_m1 = s.i_m1;
                self.meas_i_m2 = s.i_m2;
                self.counts_m1 = s.counts[0] as f64;
                self.counts_l = s.counts[1] as f64;
                self.counts_m2 = s.counts[2] as f64;
                self.device_status = f64::from(r.status.0);
            }
            None => {
                for v in [
                    &mut self.sample_tick,
                    &mut self.meas_q_g,
                    &mut self.meas_q_l,
                    &mut self.meas_q_m2,
                    &mut self.meas_x_r,
                    &mut self.meas_deflection,
                    &mut self.est_w_g,
                    &mut self.est_w_l,
                    &mut self.est_w_m2,
                    &mut self.est_deflection_rate,
                    &mut self.meas_i_m1,
                    &mut self.meas_i_m2,
                    &mut self.counts_m1,
                    &mut self.counts_l,
                    &mut self.counts_m2,
                ] {
                    *v = nan;
                }
            }
        }
    }

    pub(crate) fn fill_control(&mut self, c: &ControlLog, sent: Option<&Commands>, enabled: bool) {
        self.reference = c.reference;
        self.reference_rate = c.reference_rate;
        self.ref_stiffness = c.ref_stiffness;
        self.ref_x_r = c.ref_x_r;
        self.error = c.error;
        self.tau_m = c.tau_m;
        self.tau_m2 = c.tau_m2;
        self.faults = f64::from(c.faults);
        match sent {
            Some(c) => {
                self.i_m1_cmd = c.i_m1;
                self.i_m2_cmd = c.i_m2;
                self.enabled = f64::from(u8::from(enabled));
            }
            None => {
                self.i_m1_cmd = f64::NAN;
                self.i_m2_cmd = f64::NAN;
                self.enabled = f64::NAN;
            }
        }
    }
}

/// Write `row` into the channel-major buffer `out` (`capacity` rows per channel) at row `k`.
#[inline]
pub(crate) fn store(out: &mut [f64], capacity: usize, k: usize, row: &TickRow) {
    for (c, v) in row.values().into_iter().enumerate() {
        out[c * capacity + k] = v;
    }
}

/// The rows of a run on their way to an observer in another thread (a live view, a
/// telemetry callback), in a buffer allocated before the loop: [`push`](Self::push) never
/// allocates. When the buffer is full the row is not copied but counted in
/// [`dropped`](Self::dropped): the run's log keeps every row, only the copy for display is lost.
/// Sized with the run's `max_ticks`, it never drops. A consumer swaps a cleared queue of the same
/// capacity in (`core::mem::swap`, under its lock) and reads the full one outside the loop.
#[derive(Clone, Debug)]
pub struct RowQueue {
    rows: Vec<[f64; RUN_CHANNEL_COUNT]>,
    dropped: u64,
}

impl RowQueue {
    /// An empty queue holding up to `rows` rows (allocated now).
    pub fn with_capacity(rows: usize) -> Self {
        RowQueue {
            rows: Vec::with_capacity(rows),
            dropped: 0,
        }
    }

    /// Copy `row` in if there is room (`true`), else count it as dropped (`false`); never
    /// allocates.
    #[inline]
    pub fn push(&mut self, row: &TickRow) -> bool {
        if self.rows.len() < self.rows.capacity() {
            self.rows.push(row.values());
            true
        } else {
            self.dropped += 1;
            false
        }
    }

    /// The rows copied in since the last [`clear`](Self::clear), oldest first.
    pub fn rows(&self) -> &[[f64; RUN_CHANNEL_COUNT]] {
        &self.rows
    }

    /// Rows that found the queue full since the last [`clear`](Self::clear).
    pub fn dropped(&self) -> u64 {
        self.dropped
    }

    /// Rows the queue holds at most.
    pub fn capacity(&self) -> usize {
        self.rows.capacity()
    }

    /// Empty it and reset the dropped count, keeping the buffer.
    pub fn clear(&mut self) {
        self.rows.clear();
        self.dropped = 0;
    }
}

/// What a [`FaultEvent`] is about.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum FaultCause {
    /// A host safety limit: the run stopped safely.
    Safety(SafetyFault),
    /// A controller or driver-limit flag ([`Faults`](crate::fault::Faults) bit, by index into
    /// [`FAULT_NAMES`]), for [`FaultEvent::ticks`] ticks from [`FaultEvent::tick`] on.
    Control(usize),
    /// The backend failed (the link or a user driver).
    Backend(BackendError),
    /// The stop flag was set (Ctrl-C, or a stop request).
    StopFlag,
    /// The hosted controller failed (a calibration's reason is the controller's).
    Controller,
}

/// One entry of a run's fault log.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct FaultEvent {
    /// Control tick of the event (`t = tick * dt`).
    pub tick: u64,
    /// What happened.
    pub cause: FaultCause,
    /// For control flags: ticks the flag stayed set from `tick` on (1 for the others).
    pub ticks: u64,
}

impl FaultEvent {
    /// `safety`, `control`, `backend` or `stop`.
    pub const fn kind(&self) -> &'static str {
        match self.cause {
            FaultCause::Safety(_) | FaultCause::Controller => "safety",
            FaultCause::Control(_) => "control",
            FaultCause::Backend(_) => "backend",
            FaultCause::StopFlag => "stop",
        }
    }

    /// Stable `snake_case` name (`deflection_limit`, `link_lost`, `current_limit_m1`,
    /// `driver_error`, `link_error`, `stop_flag`, `controller_failed`, ...).
    pub fn name(&self) -> &'static str {
        match self.cause {
            FaultCause::Safety(f) => f.name(),
            FaultCause::Control(i) => FAULT_NAMES.get(i).map_or("control", |(n, _)| n),
            FaultCause::Backend(BackendError::Driver { .. }) => "driver_error",
            FaultCause::Backend(_) => "link_error",
            FaultCause::StopFlag => "stop_flag",
            FaultCause::Controller => "controller_failed",
        }
    }
}

impl fmt::Display for FaultEvent {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self.cause {
            FaultCause::Safety(s) => write!(f, "{s}"),
            FaultCause::Control(_) => write!(
                f,
                "controller flag {} set for {} tick{}",
                self.name(),
                self.ticks,
                if self.ticks == 1 { "" } else { "s" }
            ),
            FaultCause::Backend(e) => write!(f, "{e}"),
            FaultCause::StopFlag => write!(f, "stopped by request (the stop flag was set)"),
            FaultCause::Controller => write!(f, "the controller failed"),
        }
    }
}

/// Most events a [`FaultLog`] keeps; later ones are counted in [`FaultLog::dropped`] (a fixed
/// capacity: the log lives in the run's summary, set up without allocating).
pub const FAULT_LOG_CAPACITY: usize = 256;

const NO_EVENT: FaultEvent = FaultEvent {
    tick: 0,
    cause: FaultCause::StopFlag,
    ticks: 0,
};

/// The fault log of a run, built as its rows are written (the events in tick order).
#[derive(Clone, Debug, PartialEq)]
pub struct FaultLog {
    events: [FaultEvent; FAULT_LOG_CAPACITY],
    len: usize,
    /// Events not kept because the log was full.
    pub dropped: u64,
    /// Index in `events` of the open run of each control flag.
    open: [Option<usize>; 16],
    last_bits: u16,
}

impl Default for FaultLog {
    fn default() -> Self {
        FaultLog {
            events: [NO_EVENT; FAULT_LOG_CAPACITY],
            len: 0,
            dropped: 0,
            open: [None; 16],
            last_bits: 0,
        }
    }
}

impl FaultLog {
    /// The events, in tick order.
    pub fn events(&self) -> &[FaultEvent] {
        &self.events[..self.len]
    }

    pub(crate) fn push(&mut self, tick: u64, cause: FaultCause) -> Option<usize> {
        if self.len >= FAULT_LOG_CAPACITY {
            self.dropped += 1;
            return None;
        }
        self.events[self.len] = FaultEvent {
            tick,
            cause,
            ticks: 1,
        };
        self.len += 1;
        Some(self.len - 1)
    }

    /// The controller fault bits of tick `tick`: a bit newly set opens an event, a bit still
    /// set extends it, a bit cleared closes it.
    pub(crate) fn control_bits(&mut self, tick: u64, bits: u16) {
        let changed = bits ^ self.last_bits;
        for (i, (_, flag)) in FAULT_NAMES.iter().enumerate() {
            let on = bits & flag.0 != 0;
            if changed & flag.0 != 0 {
                self.open[i] = if on {
                    self.push(tick, FaultCause::Control(i))
                } else {
                    None
                };
            } else if on {
                if let Some(j) = self.open[i] {
                    self.events[j].ticks += 1;
                }
            }
        }
        self.last_bits = bits;
    }
}

/// Order statistics of one timing channel, s (nearest rank; NaN when empty).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Percentiles {
    /// Values counted.
    pub count: usize,
    /// Median.
    pub p50: f64,
    /// 99th percentile.
    pub p99: f64,
    /// 99.9th percentile.
    pub p999: f64,
    /// Largest value.
    pub max: f64,
}

impl Percentiles {
    /// Of the finite values of `v` (allocates a sorted copy: for reports, after a run).
    pub fn of(v: &[f64]) -> Percentiles {
        let mut s: Vec<f64> = v.iter().copied().filter(|x| x.is_finite()).collect();
        s.sort_by(f64::total_cmp);
        let q = |p: f64| -> f64 {
            if s.is_empty() {
                return f64::NAN;
            }
            let rank = libm::ceil(p * s.len() as f64) as usize;
            s[rank.clamp(1, s.len()) - 1]
        };
        Percentiles {
            count: s.len(),
            p50: q(0.5),
            p99: q(0.99),
            p999: q(0.999),
            max: s.last().copied().unwrap_or(f64::NAN),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::fault::Faults;
    use std::string::ToString;

    #[test]
    fn channel_names_are_unique_and_rows_round_trip() {
        for (i, a) in RUN_CHANNELS.iter().enumerate() {
            for b in &RUN_CHANNELS[i + 1..] {
                assert_ne!(a.0, b.0);
            }
        }
        let mut v = [0.0; RUN_CHANNEL_COUNT];
        for (i, x) in v.iter_mut().enumerate() {
            *x = i as f64;
        }
        let row = TickRow::from_values(v);
        assert_eq!(row.values(), v);
        assert_eq!(row.i_m1_cmd, channel_index("i_m1_cmd").unwrap() as f64);
    }

    #[test]
    fn a_name_in_both_logs_has_one_unit_and_one_description() {
        let mut shared = 0;
        for (name, unit, doc) in RUN_CHANNELS {
            if let Some((_, u, d)) = crate::sim::CHANNELS.iter().find(|c| c.0 == *name) {
                assert_eq!((unit, doc), (u, d), "{name}");
                shared += 1;
            }
        }
        assert_eq!(shared, 21);
    }

    #[test]
    fn percentiles_nearest_rank() {
        let v: Vec<f64> = (1..=1000).map(f64::from).chain([f64::NAN]).collect();
        let p = Percentiles::of(&v);
        assert_eq!(
            (p.count, p.p50, p.p99, p.p999, p.max),
            (1000, 500.0, 990.0, 999.0, 1000.0)
        );
        assert!(Percentiles::of(&[]).p50.is_nan());
    }

    #[test]
    fn control_flags_become_runs_of_ticks() {
        let m1 = Faults::CURRENT_LIMIT_M1.0;
        let sat = Faults::CONTROL_SATURATED.0;
        let mut log = FaultLog::default();
        // m1 on at ticks 2-4 and 7; saturated at 3-8.
        for (k, bits) in [0, 0, m1, m1 | sat, m1 | sat, sat, sat, m1 | sat, sat, 0]
            .into_iter()
            .enumerate()
        {
            log.control_bits(k as u64, bits);
        }
        let got: Vec<(u64, &str, u64)> = log
            .events()
            .iter()
            .map(|e| (e.tick, e.name(), e.ticks))
            .collect();
        assert_eq!(
            got,
            [
                (2, "current_limit_m1", 3),
                (3, "control_saturated", 6),
                (7, "current_limit_m1", 1)
            ]
        );
        assert_eq!(
            log.events()[0].to_string(),
            "controller flag current_limit_m1 set for 3 ticks"
        );
    }

    #[test]
    fn a_full_fault_log_counts_what_it_drops() {
        let mut log = FaultLog::default();
        let bit = Faults::WALL_CONTACT.0;
        for k in 0..(2 * FAULT_LOG_CAPACITY as u64 + 10) {
            log.control_bits(k, if k % 2 == 0 { bit } else { 0 });
        }
        assert_eq!(log.events().len(), FAULT_LOG_CAPACITY);
        assert_eq!(log.dropped, 5);
    }
}
