//! The device emulator as its own process: the paper's actuator (small deflection spring,
//! rollers at the soft end) behind the wire protocol on UDP, in real time, with the device
//! watchdog and optional link fault injection.
//!
//! ```text
//! cargo run --release --example emulate -- [ADDR] [SECONDS] [WATCHDOG_US] [OPTIONS]
//! ```
//! `ADDR` defaults to `127.0.0.1:5005`, `SECONDS` to 0 (run until killed), `WATCHDOG_US` to
//! 5000. Prints the bound address first, then the link and fault counters when it ends
//! (`SECONDS` is also how a test makes the device "die" mid-run).
//!
//! `--clock stepped` runs it on the stepped link clock (virtual time, in lockstep with its
//! host; the host must connect with the stepped clock too); default `wall`.
//!
//! Fault injection (`link::faults::LinkFaults`; probabilities per frame in [0, 1]), on the sensor
//! frames the device sends (`--sensor-*`) or the datagrams it receives (`--command-*`):
//! `--sensor-loss P`, `--sensor-corrupt-crc P`, `--sensor-duplicate P`, `--sensor-reorder P`,
//! `--sensor-delay-us N`, `--sensor-seed N`, and the same with `--command-`. Example:
//! `emulate 127.0.0.1:5005 10 5000 --sensor-loss 0.1 --command-corrupt-crc 0.05`.
//! `--encoder-offset A,B,C` adds power-up offsets to the raw counts (for calibration).

use std::sync::atomic::AtomicBool;
use std::time::Duration;
use vssea_core::control::profile::Profile;
use vssea_core::link::emulator::{Emulator, EmulatorOptions};
use vssea_core::link::faults::LinkFaults;
use vssea_core::link::protocol::DEFAULT_WATCHDOG_US;
use vssea_core::link::LinkClock;
use vssea_core::plant::dynamics::{Plant, PlantOptions, SpringModel, State};
use vssea_core::plant::hardware::SimulatedHardware;
use vssea_core::plant::sensors::{SensorModel, SensorOptions};
use vssea_core::ActuatorConfig;

fn set_fault(f: &mut LinkFaults, kind: &str, value: &str) -> Result<(), String> {
    let p = || {
        value
            .parse::<f64>()
            .map_err(|e| format!("{kind} = {value:?}: {e}"))
    };
    match kind {
        "loss" => f.loss = p()?,
        "corrupt-crc" => f.corrupt_crc = p()?,
        "duplicate" => f.duplicate = p()?,
        "reorder" => f.reorder = p()?,
        "delay-us" => {
            f.delay = Duration::from_micros(value.parse().map_err(|e| format!("{kind}: {e}"))?)
        }
        "seed" => f.seed = value.parse().map_err(|e| format!("{kind}: {e}"))?,
        _ => return Err(format!("unknown fault option --{kind}")),
    }
    Ok(())
}

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let (flags, positional): (Vec<_>, Vec<_>) = {
        let mut flags = Vec::new();
        let mut pos = Vec::new();
        let mut it = args.iter();
        while let Some(a) = it.next() {
            match a.strip_prefix("--") {
                Some(name) => {
                    let v = it.next().ok_or(format!("--{name} needs a value"))?;
                    flags.push((name.to_string(), v.clone()));
                }
                None => pos.push(a.clone()),
            }
        }
        (flags, pos)
    };
    let addr = positional
        .first()
        .cloned()
        .unwrap_or_else(|| "127.0.0.1:5005".into());
    let seconds: f64 = positional.get(1).map_or(Ok(0.0), |s| s.parse())?;
    let watchdog_timeout_us = positional
        .get(2)
        .map_or(Ok(DEFAULT_WATCHDOG_US), |s| s.parse())?;
    let mut opts = EmulatorOptions {
        watchdog_timeout_us,
        ..EmulatorOptions::default()
    };
    let mut offset = [0i64; 3];
    for (name, value) in &flags {
        if let Some(kind) = name.strip_prefix("sensor-") {
            set_fault(&mut opts.sensor_faults, kind, value)?;
        } else if let Some(kind) = name.strip_prefix("command-") {
            set_fault(&mut opts.command_faults, kind, value)?;
        } else if name == "clock" {
            opts.clock = match value.as_str() {
                "wall" => LinkClock::Wall,
                "stepped" => LinkClock::STEPPED,
                v => return Err(format!("--clock {v:?}: expected wall or stepped").into()),
            };
        } else if name == "encoder-offset" {
            let v: Vec<i64> = value
                .split(',')
                .map(|s| s.trim().parse())
                .collect::<Result<_, _>>()?;
            offset = v
                .try_into()
                .map_err(|_| "--encoder-offset needs three comma-separated counts")?;
        } else {
            return Err(format!("unknown option --{name}").into());
        }
    }
    let cfg = ActuatorConfig::paper_prototype();
    let dt = 1e-3;
    let plant_opts = PlantOptions {
        spring: SpringModel::SmallDeflection,
        ..PlantOptions::default()
    };
    let mut plant = Plant::new(&cfg, None, &plant_opts, None, dt, 10)?;
    plant.set_state(State::at_rest(&cfg, 0.0, 0.0, cfg.rollers.max));
    let sensors = SensorModel::new(&cfg, &SensorOptions::default(), dt)?;
    let hw =
        SimulatedHardware::new(plant, sensors, Profile::Constant(0.0)).with_encoder_offset(offset);
    let mut emu = Emulator::bind(hw, addr.as_str(), opts)?;
    println!(
        "vssea emulator on {} ({} clock)",
        emu.local_addr()?,
        opts.clock.name()
    );
    let ticks = (seconds > 0.0).then(|| (seconds / dt).round() as u64);
    let ran = emu.run(ticks, &AtomicBool::new(false))?;
    let (out, inc) = emu.injected();
    println!("{ran} periods; {:?}", emu.stats());
    if !opts.sensor_faults.is_none() || !opts.command_faults.is_none() {
        println!("injected into sensor frames: {out:?}");
        println!("injected into received datagrams: {inc:?}");
    }
    if let Some(t) = emu.watchdog_trip() {
        println!("watchdog tripped: {t:?}");
    }
    Ok(())
}
