//! Stale inputs, the paper's point: during the step steer a sensor's frames are
//! withheld from the VDC for 300 ms, as a cut connector C1 would. The VDC first keeps
//! using the last received value; once the signal has been missing longer than its
//! intervention threshold the diagnostic fires (VDC_Status says Degraded), the
//! fallback runs, and when the frames come back the VDC recovers after its recovery
//! time. Everything is read off the VDC's outputs and off the VDC_Status frames it
//! sent (recorded on its bus), decoded through the rig DBC. The cut is a drop fault on
//! the gateway, B2->B1, as in a campaign.
//!
//! - YRS_Data withheld: yaw rate and lateral acceleration both gone, nothing to close
//!   the loop on: the fallback releases the brakes (mode Fault).
//! - SAS_Data withheld: steering gone: the fallback keeps only the friction bound on
//!   the measured yaw rate (mode Fallback).

use dbc::codec::MessageCodec;
use integration_tests::rig::{EcuSample, Ecus, ecu_samples, step_steer_closed_loop};
use rig::{SimRun, Withhold};
use rt_plant::ecu::vdc::{SignalSet, VdcMode, VdcOutput};
use rt_plant::ecu::wire::rig_dbc;
use rt_plant::ecu::{AbsParams, VdcParams};
use rt_plant::vehicle::GRAVITY;

const CUT_FROM: f64 = 1.3;
const CUT_UNTIL: f64 = 1.6;
/// The cut as the VDC sees it: the gateway drops the frames that reach it in
/// [CUT_FROM, CUT_UNTIL), which the sensors sent on their 10 ms cycle at the same
/// phase as the VDC's steps; a frame sent at a step's time is still on its way (bus,
/// gateway, bus) at that step, so the VDC misses the first dropped frame one cycle
/// later and sees the first frame after the cut one cycle after it ends.
const SEEN_FROM: f64 = CUT_FROM + 0.01;
const SEEN_UNTIL: f64 = CUT_UNTIL + 0.01;
const EPS: f64 = 1e-9;

fn run_with_cut(raw_id: u32) -> SimRun {
    let ecus = Ecus {
        vdc: Some(VdcParams::default()),
        abs: Some(AbsParams::default()),
        withhold: vec![Withhold {
            raw_id,
            from_s: CUT_FROM,
            until_s: CUT_UNTIL,
        }],
        record_buses: true,
        ..Ecus::default()
    };
    step_steer_closed_loop(&ecus)
}

/// Walks the cut: the held value (read by `value`) stays the last one received until
/// the diagnostic fires after `threshold`, then `degraded_check` holds for every
/// degraded cycle; returns (time to fire, time to recover after the frames return).
fn check_cut(
    run: &SimRun,
    signal: SignalSet,
    threshold: f64,
    mode_when_degraded: VdcMode,
    value: impl Fn(&VdcOutput) -> f64,
    mut degraded_check: impl FnMut(f64, &VdcOutput),
) -> (f64, f64) {
    let params = VdcParams::default();
    let cycle = params.cycle_s;
    let recovery = params.diagnostics.recovery_s;
    let ecu: Vec<EcuSample> = ecu_samples(run);
    let last_before = ecu
        .iter()
        .rfind(|s| s.t < SEEN_FROM - EPS)
        .expect("cycles before the cut");
    let held = value(&last_before.vdc);
    assert!(
        held.abs() > 0.1,
        "the signal is far from zero when the cut starts"
    );
    let mut fired_at = None;
    let mut recovered_at = None;
    for s in &ecu {
        let o = &s.vdc;
        if s.t < SEEN_FROM - EPS {
            assert!(!o.degraded, "degraded before the cut at {}", s.t);
        } else if s.t < SEEN_UNTIL - EPS {
            assert!(o.held.contains(signal), "not held at {}", s.t);
            if o.degraded {
                fired_at.get_or_insert(s.t);
                assert_eq!(o.mode, mode_when_degraded, "at {}", s.t);
                assert!(o.missing.contains(signal));
                degraded_check(s.t, o);
            } else {
                assert!(fired_at.is_none(), "flickered back at {}", s.t);
                assert_eq!(value(o), held, "last value held at {}", s.t);
                assert_eq!(o.mode, VdcMode::Active);
            }
        } else if !o.degraded && recovered_at.is_none() {
            recovered_at = Some(s.t);
            assert_eq!(o.mode, VdcMode::Active);
        }
    }
    let fired = fired_at.expect("the diagnostic fired during the cut") - SEEN_FROM;
    let recovered = recovered_at.expect("the VDC recovered") - SEEN_UNTIL;
    // The last frame before the cut came one cycle before it; the diagnostic fires at
    // the first step where the signal has been missing longer than the threshold.
    assert!(
        fired + cycle > threshold && fired <= threshold + EPS,
        "fired after {fired} s"
    );
    assert!(
        (recovered - recovery).abs() < cycle / 2.0,
        "recovered after {recovered} s"
    );

    // The bus says so too: VDC_Degraded and VDC_Mode in the VDC_Status frames.
    let dbc = rig_dbc();
    let status = MessageCodec::new(dbc.message_by_name("VDC_Status").unwrap());
    let degraded = status.signal_index("VDC_Degraded").unwrap();
    let mode = status.signal_index("VDC_Mode").unwrap();
    let read = |data: &[u8], i| status.decode_signal(data, i).unwrap().1;
    let status_id = dbc.message_by_name("VDC_Status").unwrap().id.id();
    let b1 = &run.bus_frames.as_ref().expect("the buses were recorded")[0];
    let degraded_frames: Vec<f64> = b1
        .iter()
        .filter(|(_, f)| f.raw_id() == status_id)
        .filter(|(_, f)| read(f.data(), degraded) == 1.0)
        .map(|(t, f)| {
            assert_eq!(read(f.data(), mode), f64::from(mode_when_degraded.raw()));
            t.as_secs_f64()
        })
        .collect();
    assert!(
        !degraded_frames.is_empty(),
        "no VDC_Status frame said Degraded"
    );
    let status_cycle = 0.02;
    let first = degraded_frames[0];
    let last = degraded_frames[degraded_frames.len() - 1];
    assert!(first >= SEEN_FROM + fired - EPS && first <= SEEN_FROM + fired + status_cycle);
    assert!(last >= SEEN_UNTIL - EPS && last < SEEN_UNTIL + recovered);
    (fired, recovered)
}

#[test]
fn withheld_yaw_rate_frames_are_held_then_diagnosed_then_recovered() {
    let run = run_with_cut(0x130);
    let threshold = VdcParams::default()
        .diagnostics
        .yaw_rate
        .intervention_threshold_s;
    let fall = VdcParams::default().brakes.fall_bar_per_s * 1e5 * 0.01;
    let mut previous: Option<[f64; 4]> = None;
    let mut released_at = None;
    let (fired, recovered) = check_cut(
        &run,
        SignalSet::YAW_RATE,
        threshold,
        VdcMode::Fault,
        |o| o.used.yaw_rate,
        |t, o| {
            assert!(o.missing.contains(SignalSet::LATERAL_ACCELERATION));
            // Brakes released at the fall rate, never re-applied during the cut.
            if let Some(p) = previous {
                for (now, before) in o.brake_pa.iter().zip(p) {
                    assert!(*now <= before && before - now <= fall + 1.0, "at {t}");
                }
            }
            previous = Some(o.brake_pa);
            if o.brake_pa == [0.0; 4] {
                released_at.get_or_insert(t);
            }
        },
    );
    let released = released_at.expect("brakes released during the cut");
    println!(
        "YRS_Data withheld {CUT_FROM} to {CUT_UNTIL} s: last yaw rate held, diagnostic after \
         {fired:.3} s (threshold {threshold} s), brakes released by {released:.2} s, \
         recovered {recovered:.3} s after the frames returned"
    );
}

#[test]
fn withheld_steering_frames_are_held_then_diagnosed_then_recovered() {
    let run = run_with_cut(0xC2);
    let threshold = VdcParams::default()
        .diagnostics
        .steer
        .intervention_threshold_s;
    let mut checked = 0;
    let (fired, recovered) = check_cut(
        &run,
        SignalSet::STEER,
        threshold,
        VdcMode::Fallback,
        |o| o.used.steer_sw,
        |t, o| {
            // Without the steering the target is the measured yaw rate bounded by
            // friction: the VDC still catches a yaw rate beyond mu g / v.
            let bound = GRAVITY / o.used.speed.max(1.0);
            let want = o.used.yaw_rate.clamp(-bound, bound);
            assert!((o.yaw_rate_target - want).abs() < 1e-12, "at {t}");
            checked += 1;
        },
    );
    assert!(checked > 10);
    println!(
        "SAS_Data withheld {CUT_FROM} to {CUT_UNTIL} s: last steering angle held, diagnostic \
         after {fired:.3} s (threshold {threshold} s), fallback for {checked} cycles, recovered \
         {recovered:.3} s after the frames returned"
    );
}
