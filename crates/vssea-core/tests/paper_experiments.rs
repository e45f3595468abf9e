//! Contract: the paper's experiments (Section IV, Figs. 9-15), taken from the core's one table
//! of them (`vssea_core::sim::experiments`, the same scenarios Python runs), with the paper's
//! gains, and their qualitative outcome asserted. Where a claim does not reproduce with the
//! prototype's parameters, the test asserts what does happen and names the reason
//! (`docs/dynamics.md`, "What the experiments show").
//!
//! Conventions: the load `tau_l` enters the link equation as `-tau_l` (Eq. 1), so a positive
//! load deflects the link negatively (`q_l - q_g < 0`); "soft" and "stiff" are the prototype's
//! 21 and 985 Nm/rad at zero deflection.

use std::f64::consts::{FRAC_PI_2, PI, TAU};
use std::sync::OnceLock;
use vssea_core::control::{Mode, Motor2Mode};
use vssea_core::fault::Faults;
use vssea_core::map::{BuildOptions, TorqueMap};
use vssea_core::plant::dynamics::{CurrentLimit, Wall, WallSide};
use vssea_core::sim::experiments::{self, Value, SOFT, STIFF};
use vssea_core::sim::spec::ScenarioSpec;
use vssea_core::sim::{run, Channel, Recording, Scenario};
use vssea_core::ActuatorConfig;

fn cfg() -> ActuatorConfig {
    ActuatorConfig::paper_prototype()
}

/// One map for the whole file (64 x 64 is ample for these qualitative checks).
fn map() -> &'static TorqueMap {
    static MAP: OnceLock<TorqueMap> = OnceLock::new();
    MAP.get_or_init(|| {
        TorqueMap::build(
            &cfg(),
            BuildOptions {
                nx: 64,
                nq: 64,
                q_max: None,
            },
        )
        .unwrap()
    })
}

fn sim(sc: &Scenario<'_>) -> Recording {
    run(&cfg(), Some(map()), sc).unwrap()
}

/// The table's scenario of experiment (or panel) `name` in `mode` / `variant` with the
/// paper's parameters changed by `overrides`.
fn spec(
    name: &str,
    mode: Option<&str>,
    variant: Option<&str>,
    overrides: &[(&str, Value)],
) -> ScenarioSpec {
    let (e, m, v) = experiments::resolve(name, mode, variant).unwrap();
    let p = e.params(m, v, overrides).unwrap();
    e.spec(&p, &cfg(), Some(map())).unwrap()
}

const N: fn(f64) -> Value = Value::Number;

/// Samples of a channel with `from <= t < to`.
fn window(r: &Recording, c: Channel, from: f64, to: f64) -> Vec<f64> {
    let t = r.get(Channel::Time);
    r.get(c)
        .iter()
        .zip(t)
        .filter(|(_, &t)| t >= from && t < to)
        .map(|(v, _)| *v)
        .collect()
}

fn peak_to_peak(v: &[f64]) -> f64 {
    v.iter().cloned().fold(f64::NEG_INFINITY, f64::max)
        - v.iter().cloned().fold(f64::INFINITY, f64::min)
}

fn max_abs(v: &[f64]) -> f64 {
    v.iter().fold(0.0, |m, x| m.max(x.abs()))
}

fn rms(v: &[f64]) -> f64 {
    (v.iter().map(|x| x * x).sum::<f64>() / v.len() as f64).sqrt()
}

fn last(r: &Recording, c: Channel) -> f64 {
    r.get(c)[r.ticks - 1]
}

/// Deflection at which the map's spring torque equals `tau` at stiffness `k`, with the rollers
/// where the stiffness loop puts them (the core's bisection, which Fig. 14's scenario uses).
fn deflection_for_torque(k: f64, tau: f64) -> f64 {
    experiments::deflection_for_torque(&cfg(), map(), k, tau).unwrap()
}

/// Fig. 9: Eq. 12 holds the gear at pi/2; a load after 2 s deflects the link by about
/// load / stiffness (5 Nm soft, 15 Nm stiff), because the link is not fed back.
#[test]
fn fig9_gear_pid_holds_and_the_link_deflects_by_load_over_stiffness() {
    for (panel, k, load) in [("fig9_soft", SOFT, 5.0), ("fig9_stiff", STIFF, 15.0)] {
        let s = spec(panel, None, None, &[]);
        let sc = s.scenario(&cfg()).unwrap();
        assert_eq!(sc.controller.mode, Mode::GearPosition);
        assert_eq!(sc.load.at(4499, 1e-3).value, load);
        let r = sim(&sc);
        let before = window(&r, Channel::Deflection, 1.5, 2.0);
        assert!(
            max_abs(&before) < 1e-4,
            "k {k}: unloaded deflection {}",
            max_abs(&before)
        );
        // The gear stays regulated: a P offset of load / Kp.
        let gear_err = (last(&r, Channel::GearAngle) - FRAC_PI_2).abs();
        assert!(
            gear_err < 1.5 * load / 15000.0 + 1e-4,
            "k {k}: gear error {gear_err}"
        );
        let q = last(&r, Channel::Deflection);
        assert!(q < 0.0, "a positive load deflects the link back");
        // About load / stiffness: exactly the map's static deflection, within 10 % of the linear one.
        let exact = deflection_for_torque(k, load);
        assert!(
            (q.abs() / exact - 1.0).abs() < 0.01,
            "k {k}: {q} vs {exact}"
        );
        assert!(
            (q.abs() / (load / k) - 1.0).abs() < 0.1,
            "k {k}: {q} vs {}",
            load / k
        );
        assert!(
            peak_to_peak(&window(&r, Channel::Deflection, 4.0, 4.5)) < 1e-3,
            "k {k}: settled"
        );
    }
}

/// Fig. 10a: with the link fed back (Eq. 13), the stiff mode rejects a 10 Nm load: the link
/// stays within ~load / Kp of pi/2, five times closer than the gear loop would hold it.
#[test]
fn fig10_link_pid_in_stiff_mode_rejects_10_nm() {
    let s = spec("fig10_stiff", None, None, &[]);
    let sc = s.scenario(&cfg()).unwrap();
    assert_eq!((sc.controller.mode, sc.duration), (Mode::LinkPosition, 5.0));
    assert_eq!(sc.load.at(2499, 1e-3).value, 0.0);
    assert_eq!(sc.load.at(2500, 1e-3).value, 10.0);
    let r = sim(&sc);
    let err = (last(&r, Channel::LinkAngle) - FRAC_PI_2).abs();
    assert!(err < 1.5 * 10.0 / 5000.0, "link error {err}");
    assert!(
        err < 0.2 * 10.0 / STIFF,
        "no better than the gear loop: {err}"
    );
    assert!(
        peak_to_peak(&window(&r, Channel::LinkAngle, 4.0, 5.0)) < 2e-3,
        "settled"
    );
}

/// Fig. 10b: in soft mode the link loop vibrates. With the prototype's relative damping
/// (1.5 Nm s/rad) the loop is unstable and settles into a saturated limit cycle; the paper's
/// "tolerates less than 1 Nm" is not a load threshold here (see `docs/dynamics.md`).
#[test]
fn fig10_link_pid_in_soft_mode_vibrates() {
    let s = spec("fig10_soft", None, None, &[]);
    let sc = s.scenario(&cfg()).unwrap();
    assert_eq!(sc.load.at(3000, 1e-3).value, 0.5);
    let r = sim(&sc);
    let pp = peak_to_peak(&window(&r, Channel::LinkAngle, 2.0, 4.0));
    assert!(pp > 0.1, "soft link loop should vibrate: p-p {pp}");
    assert!(r.summary.faults.contains(Faults::CONTROL_SATURATED));
}

/// The dependence the linear model predicts (`docs/dynamics.md` section 6): Eq. 13's derivative
/// gives the spring mode negative damping; only the relative (VSAM) damping stabilises it. Stiff: stable from ~0.8 Nm s/rad.
/// Soft: needs ~2.2 Nm s/rad, and then settles (with vibrations) and rejects loads.
#[test]
fn fig10_stability_depends_on_the_relative_damping() {
    let case = |k: f64, b_rel: f64| {
        let mut c = cfg();
        c.vsam.relative_damping = b_rel;
        let m = TorqueMap::build(
            &c,
            BuildOptions {
                nx: 32,
                nq: 32,
                q_max: None,
            },
        )
        .unwrap();
        // Fig. 10's scenario with 1 Nm from 3 s for 5 s in either mode.
        let over = [
            ("stiffness", N(k)),
            ("load", N(1.0)),
            ("load_time", N(3.0)),
            ("duration", N(5.0)),
        ];
        let s = spec("fig10", None, None, &over);
        let sc = s.scenario(&c).unwrap();
        let r = run(&c, Some(&m), &sc).unwrap();
        peak_to_peak(&window(&r, Channel::LinkAngle, 4.5, 5.0))
    };
    assert!(case(STIFF, 0.5) > 1e-2, "stiff, 0.5 Nm s/rad: unstable");
    assert!(case(STIFF, 1.5) < 2e-3, "stiff, 1.5 Nm s/rad: stable");
    assert!(
        case(SOFT, 2.0) > 1e-2,
        "soft, 2.0 Nm s/rad: still a limit cycle"
    );
    assert!(case(SOFT, 2.5) < 2e-3, "soft, 2.5 Nm s/rad: stable");
}

/// Fig. 11: `K (1 - cos(2 pi f (t - 1)))` tracking with Eq. 13, with the motors as electrical
/// machines (the default): motor 1's driver cannot push current beyond the speed at which the
/// back-EMF uses its 47 V, `V_max k_n / N = 2.17` rad/s at the output.
/// - 0.1 Hz, K = 2 pi needs 3.95 rad/s: both modes hit the voltage limit and fall behind. At
///   0.05 Hz (1.97 rad/s) stiff follows through 4 pi (unlimited motion range) and soft is far
///   worse (its limit cycle).
/// - 1 Hz, K = pi/2 needs 9.9 rad/s and ~270 Nm: both fail. At K = 0.25 rad (1.57 rad/s, the
///   paper's ~pi/2 rad/s) stiff follows and soft is several times worse. With the drivers
///   ideal and unlimited, stiff follows K = pi/2 while soft still fails: the bandwidth claim
///   holds; the 1 Hz, pi/2 case is beyond the prototype's motor 1 (`docs/dynamics.md`).
#[test]
fn fig11_tracking_soft_fails_at_1_hz_stiff_follows() {
    use vssea_core::plant::dynamics::MotorModel;
    let track = |k: f64, amp: f64, f: f64, unlimited: bool, dur: f64| {
        let over = [
            ("stiffness", N(k)),
            ("amplitude", N(amp)),
            ("frequency", N(f)),
            ("duration", N(dur)),
        ];
        let s = spec("fig11", None, None, &over);
        let mut sc = s.scenario(&cfg()).unwrap();
        if unlimited {
            sc.plant.current_limit = CurrentLimit::None;
            sc.plant.motor_model = MotorModel::CurrentSource;
            sc.controller.pid.output_limit = f64::INFINITY;
            sc.controller.pid.integral_limit = f64::INFINITY;
        }
        let r = sim(&sc);
        (max_abs(&window(&r, Channel::Error, 1.0, dur)), r)
    };
    // The table's panels are the paper's: K = 2 pi at 0.1 Hz for 6 s, K = pi/2 at 1 Hz for 2.5 s.
    for (panel, amp, f, dur) in [
        ("fig11_stiff_slow", TAU, 0.1, 6.0),
        ("fig11_soft_fast", FRAC_PI_2, 1.0, 2.5),
    ] {
        let s = spec(panel, None, None, &[]);
        let sc = s.scenario(&cfg()).unwrap();
        assert_eq!(sc.duration, dur, "{panel}");
        let top = sc.reference.at((1000.0 + 500.0 / f) as u64, 1e-3).value;
        assert!((top - 2.0 * amp).abs() < 1e-9, "{panel}: peak {top}");
    }
    let c = cfg();
    let w_max = c.motor1.max_voltage() * c.motor1.speed_constant / c.gear.ratio;
    let (stiff_paper, r) = track(STIFF, TAU, 0.1, false, 6.0);
    assert!(r.summary.faults.contains(Faults::VOLTAGE_LIMIT_M1));
    let w_top = max_abs(r.get(Channel::GearSpeed));
    assert!(
        w_top <= w_max && w_top > 0.95 * w_max,
        "the gear runs at the voltage-limited speed: {w_top} of {w_max} rad/s"
    );
    assert!(
        stiff_paper > 1.0,
        "K = 2 pi at 0.1 Hz is out of reach: {stiff_paper}"
    );

    let (stiff_slow, r) = track(STIFF, TAU, 0.05, false, 12.0);
    assert!(stiff_slow < 0.002, "stiff 0.05 Hz error {stiff_slow}");
    let top = r
        .get(Channel::LinkAngle)
        .iter()
        .cloned()
        .fold(0.0, f64::max);
    assert!(top > 4.0 * PI - 0.01, "the link turns through 4 pi: {top}");
    let (soft_slow, _) = track(SOFT, TAU, 0.05, false, 12.0);
    assert!(
        soft_slow > 10.0 * stiff_slow,
        "soft 0.05 Hz error {soft_slow}"
    );

    let (soft_fast, _) = track(SOFT, FRAC_PI_2, 1.0, false, 2.5);
    assert!(
        soft_fast > 0.5 * FRAC_PI_2,
        "soft must fail at 1 Hz: {soft_fast}"
    );
    let (stiff_fast, r) = track(STIFF, FRAC_PI_2, 1.0, false, 2.5);
    assert!(
        r.summary.faults.contains(Faults::VOLTAGE_LIMIT_M1),
        "stiff 1 Hz reaches the voltage limit"
    );
    assert!(
        stiff_fast > 0.5 * FRAC_PI_2,
        "with the real motor stiff cannot follow: {stiff_fast}"
    );
    let (stiff_small, r) = track(STIFF, 0.25, 1.0, false, 2.5);
    assert!(r.summary.faults.is_empty(), "{:?}", r.summary.faults);
    let (soft_small, _) = track(SOFT, 0.25, 1.0, false, 2.5);
    assert!(
        stiff_small < 0.02 * 0.5 && soft_small > 3.0 * stiff_small,
        "1 Hz, K = 0.25: stiff {stiff_small}, soft {soft_small}"
    );
    let (stiff_free, r) = track(STIFF, FRAC_PI_2, 1.0, true, 2.5);
    assert!(
        stiff_free < 0.03 * TAU,
        "stiff follows 1 Hz without the drive's limits: {stiff_free}"
    );
    let needed = max_abs(&window(&r, Channel::TauM, 1.0, 2.5));
    assert!(
        needed > cfg().peak_output_torque() / cfg().gear.efficiency,
        "needed {needed} Nm"
    );
    let (soft_free, _) = track(SOFT, FRAC_PI_2, 1.0, true, 2.5);
    assert!(
        soft_free > 0.2 * FRAC_PI_2,
        "soft still fails without limits: {soft_free}"
    );
}

fn wall() -> Wall {
    Wall {
        angle: 0.0,
        stiffness: 1e4,
        damping: 20.0,
        side: WallSide::Above,
    }
}

/// Fig. 12: force control by the deflection PID (Eq. 14, with the sign that makes it negative
/// feedback) against a wall: regulation and tracking, soft and stiff. The deflection settles
/// with a P offset `tau_s / Kp` (Ki = 15 integrates it away over minutes, Kp / Ki ~ 170 s).
#[test]
fn fig12_force_regulation_and_tracking() {
    for (mode, k, dq) in [("soft", SOFT, -0.2), ("stiff", STIFF, -0.02)] {
        let s = spec("fig12", Some(mode), Some("regulation"), &[]);
        let sc = s.scenario(&cfg()).unwrap();
        assert_eq!(sc.wall, Some(wall()));
        assert_eq!(sc.reference.at(3999, 1e-3).value, dq);
        let r = sim(&sc);
        let q = last(&r, Channel::Deflection);
        let tau_s = last(&r, Channel::SpringTorque);
        assert!(
            (q - dq).abs() < 1.2 * tau_s.abs() / 2500.0 + 2e-4,
            "k {k}: {q} vs {dq}"
        );
        assert!(
            peak_to_peak(&window(&r, Channel::Deflection, 3.0, 4.0)) < 1e-3,
            "k {k}: settled"
        );
        // The link presses the wall with the spring torque (static balance).
        let wall_t = last(&r, Channel::WallTorque);
        assert!(
            (wall_t - tau_s).abs() < 0.02 * tau_s.abs(),
            "k {k}: wall {wall_t} vs tau_s {tau_s}"
        );
        assert!(
            -tau_s > 0.0,
            "a negative deflection reference pushes the link into the wall"
        );

        let s = spec("fig12", Some(mode), Some("tracking"), &[]);
        let sc = s.scenario(&cfg()).unwrap();
        // dq + dq/2 sin(2 pi 0.5 (t - 1)): at t = 1.5 s, the crest 1.5 dq.
        assert!((sc.reference.at(1500, 1e-3).value - 1.5 * dq).abs() < 1e-12);
        let r = sim(&sc);
        let torque = window(&r, Channel::SpringTorque, 2.0, 4.0);
        let err = max_abs(&window(&r, Channel::Error, 2.0, 4.0));
        let swing = peak_to_peak(&torque);
        // The map's torque swing over the reference swing; statically the P loop reaches about
        // Kp / (Kp + k) of the reference (0.72 in stiff mode).
        let x = vssea_core::mechanism::vsam::Vsam::new(&cfg())
            .unwrap()
            .roller_for_stiffness(k);
        let ideal = map().lookup(x, 1.5 * dq.abs()).torque - map().lookup(x, 0.5 * dq.abs()).torque;
        assert!(
            swing > 0.9 * 2500.0 / (2500.0 + k) * ideal,
            "k {k}: the force follows the sinusoid: {swing} of {ideal}"
        );
        assert!(
            err < 1.5 * max_abs(&torque) / 2500.0 + 5e-4,
            "k {k}: tracking error {err}"
        );
    }
}

/// Eq. 14's direction: as printed (positive gains on `q_l - q_g`) it is positive feedback: the
/// gear runs away (dragging the link off the wall); our sign convention converges.
#[test]
fn fig12_literal_eq14_sign_runs_away() {
    let s = spec(
        "fig12_stiff",
        None,
        None,
        &[("start", N(0.2)), ("duration", N(1.5))],
    );
    let mut sc = s.scenario(&cfg()).unwrap();
    let ours = sim(&sc);
    assert!((last(&ours, Channel::Deflection) + 0.02).abs() < 0.01);
    let g = &mut sc.controller.pid.gains;
    (g.kp, g.ki, g.kd) = (-g.kp, -g.ki, -g.kd);
    let literal = sim(&sc);
    let gear = last(&literal, Channel::GearAngle);
    assert!(
        gear < -1.0,
        "the literal sign should run away: q_g = {gear}"
    );
    assert!(
        last(&literal, Channel::WallTorque) == 0.0,
        "and leave the wall"
    );
}

/// Fig. 13: stiffness modulation at equilibrium (gear held at 0, no load): the rollers make one
/// soft -> stiff -> soft cycle (1 - cos in roller position, as the paper's motor-2 position
/// control). At equilibrium the leaves put no load on the rollers, so motor 2 draws ~no current
/// while holding (what remains, < 1 % of its rating, is the integrator hunting the encoder's
/// quantization), little at 0.1 Hz, more at 1 Hz (inertia and friction of the VSAM); at 1 Hz
/// softest -> stiffest takes 0.5 s.
#[test]
fn fig13_stiffness_modulation_at_equilibrium() {
    let c = cfg();
    let (x_soft, x_stiff) = (c.rollers.max - 2e-5, c.rollers.min + 2e-5);
    let cycle = |panel: &str, f: f64| {
        let s = spec(panel, None, None, &[]);
        let sc = s.scenario(&c).unwrap();
        assert_eq!(sc.controller.motor2_mode, Motor2Mode::Roller);
        assert_eq!(sc.duration, 2.0 + 1.0 / f);
        // Soft end, stiff end half a period after the start, soft end again after one.
        for (t, x) in [
            (1.0, x_soft),
            (1.0 + 0.5 / f, x_stiff),
            (1.0 + 1.0 / f, x_soft),
        ] {
            let got = sc.stiffness.at((t * 1000.0) as u64, 1e-3).value;
            assert!((got - x).abs() < 1e-12, "{panel} t {t}: {got} vs {x}");
        }
        sim(&sc)
    };
    let slow = cycle("fig13_slow", 0.1);
    let fast = cycle("fig13_fast", 1.0);
    for (f, r) in [(0.1, &slow), (1.0, &fast)] {
        let hold = rms(&window(r, Channel::Current2, 0.0, 1.0));
        let after = rms(&window(r, Channel::Current2, 1.5 + 1.0 / f, 2.0 + 1.0 / f));
        assert!(
            hold < 0.05 && after < 0.05,
            "f {f}: holding current {hold} / {after} A"
        );
        assert!(
            max_abs(r.get(Channel::HoldTorque)) < 1e-9,
            "f {f}: no roller load at equilibrium"
        );
        assert!(
            max_abs(&window(r, Channel::Deflection, 0.0, 2.0 + 1.0 / f)) < 1e-6,
            "f {f}: at equilibrium"
        );
        assert!(
            !r.summary.faults.contains(Faults::CURRENT_LIMIT_M2),
            "f {f}: bounded current"
        );
    }
    let i_slow = rms(&window(&slow, Channel::Current2, 1.0, 11.0));
    let i_fast = rms(&window(&fast, Channel::Current2, 1.0, 2.0));
    assert!(i_slow < 0.2, "0.1 Hz: {i_slow} A rms");
    assert!(i_fast > 5.0 * i_slow, "1 Hz: {i_fast} A rms vs {i_slow}");
    let k = window(&fast, Channel::StiffnessZero, 1.0, 1.5);
    assert!(
        k[0] < 1.05 * SOFT && k[k.len() - 1] > 0.95 * STIFF,
        "softest -> stiffest in 0.5 s: {} -> {}",
        k[0],
        k[k.len() - 1]
    );
}

/// Fig. 14 (and 15): 10 % stiffness modulation while the deflection is regulated against the
/// wall, at the same output torque (5 Nm) in soft and stiff mode (between k and 1.1 k soft,
/// 0.9 k and k stiff: the ends of the travel): the deflection reference is the deflection of
/// 5 Nm plus Eq. 14's P offset, 5 Nm / Kp, so both modes settle at 5 Nm. Motor 2's current stays
/// bounded and is larger in soft mode (larger deflection, larger axial roller force); so is its
/// energy.
#[test]
fn fig14_modulation_away_from_equilibrium() {
    let case = |k: f64, mid: f64| {
        let panel = if k == SOFT {
            "fig14_soft"
        } else {
            "fig14_stiff"
        };
        let s = spec(panel, None, None, &[]);
        let sc = s.scenario(&cfg()).unwrap();
        // The reference ramps to the deflection of 5 Nm plus Eq. 14's P offset 5 Nm / Kp; the
        // stiffness reference is mid +- 5 % of k at 0.5 Hz from 2 s.
        let kp = vssea_core::control::DEFLECTION_GAINS.kp;
        let dq = -(deflection_for_torque(k, 5.0) + 5.0 / kp);
        assert!(
            (sc.reference.at(3999, 1e-3).value - dq).abs() < 1e-15,
            "{panel}"
        );
        assert_eq!(sc.stiffness.at(2000, 1e-3).value, mid, "{panel}");
        assert!((sc.stiffness.at(2500, 1e-3).value - (mid + 0.05 * k)).abs() < 1e-9 * k);
        assert_eq!(sc.wall, Some(wall()));
        let r = sim(&sc);
        let torque = window(&r, Channel::SpringTorque, 1.5, 2.0);
        let mean = torque.iter().sum::<f64>() / torque.len() as f64;
        assert!(
            (mean.abs() - 5.0).abs() < 0.25,
            "k {k}: output torque {mean} Nm before the modulation"
        );
        let i = window(&r, Channel::Current2, 2.0, 4.0);
        let e = r.get(Channel::Motor2Electrical);
        (rms(&i), max_abs(&i), e[r.ticks - 1] - e[2000], r)
    };
    let (soft_rms, soft_max, soft_e, r) = case(SOFT, 1.05 * SOFT);
    let (stiff_rms, stiff_max, stiff_e, _) = case(STIFF, 0.95 * STIFF);
    let cont = cfg().motor2.current_continuous;
    assert!(
        soft_max < cont && stiff_max < cont,
        "bounded: {soft_max} {stiff_max} A"
    );
    assert!(
        soft_rms > 2.0 * stiff_rms,
        "soft {soft_rms} A rms vs stiff {stiff_rms}"
    );
    assert!(
        soft_e > stiff_e && stiff_e > 0.0,
        "energy: soft {soft_e} J, stiff {stiff_e} J"
    );
    let k = window(&r, Channel::StiffnessZero, 2.0, 4.0);
    let swing = peak_to_peak(&k) / SOFT;
    assert!((swing - 0.1).abs() < 0.02, "10 % modulation: {swing}");
}
