//! The ECUs' cycle allocates nothing: `VdcNode::receive` and `VdcNode::poll` (decode,
//! diagnostics, strategy, encode with counter and checksum), `Vdc::step`, `Abs::step`
//! and `SensorModel::apply`, in steady state after construction. Counted by a global
//! allocator wrapper, per thread.

use std::time::Duration;

use rt_plant::Sensors;
use rt_plant::ecu::sensors::{ChannelParams, SensorModel, SensorParams};
use rt_plant::ecu::vdc::VdcInputs;
use rt_plant::ecu::wire::{MessagePlan, rig_dbc};
use rt_plant::ecu::{Abs, AbsParams, Vdc, VdcNode, VdcParams};
use test_support::counting_alloc::{CountingAllocator, allocations};

#[global_allocator]
static ALLOCATOR: CountingAllocator = CountingAllocator;

#[test]
fn ecu_cycles_do_not_allocate() {
    let dbc = rig_dbc();
    let plan = |name: &str, signals: &[&str], counter: &str, checksum: Option<&str>| {
        MessagePlan::new(&dbc, "bench.dbc", name, signals, Some(counter), checksum).unwrap()
    };
    let sas = plan(
        "SAS_Data",
        &["SteeringWheelAngle", "SAS_Status"],
        "SAS_AliveCounter",
        Some("SAS_Checksum"),
    );
    let yrs = plan(
        "YRS_Data",
        &["YawRate", "LateralAcceleration", "YRS_Status"],
        "YRS_AliveCounter",
        Some("YRS_Checksum"),
    );
    let wss = plan(
        "WSS_Data",
        &[
            "WheelSpeedFL",
            "WheelSpeedFR",
            "WheelSpeedRL",
            "WheelSpeedRR",
            "WSS_Status",
        ],
        "WSS_AliveCounter",
        None,
    );
    let mut node = VdcNode::new(&dbc, "bench.dbc", VdcParams::default()).unwrap();
    let mut vdc = Vdc::new(VdcParams::default());
    let mut abs = Abs::new(AbsParams::default());
    let noisy = ChannelParams {
        offset: 0.001,
        noise_std: 0.002,
        delay_s: 0.02,
    };
    let mut sensors = SensorModel::new(
        &SensorParams {
            seed: 1,
            yaw_rate: noisy,
            wheel_speed: noisy,
            ..SensorParams::default()
        },
        0.01,
    );
    let before = allocations();
    let mut sent = 0usize;
    let mut braked = false;
    for k in 0..500u64 {
        let now = Duration::from_millis(10 * k);
        let counter = (k % 15) as u8;
        // A growing oversteer, so the strategy brakes and the rate limits act.
        let yaw = 0.3 * (k as f64 / 100.0).min(2.0);
        let truth = Sensors {
            yaw_rate: yaw,
            wheel_speed: [72.0; 4],
            ..Sensors::default()
        };
        let sensed = sensors.apply(&truth);
        node.receive(&sas.encode(&[20.0, 0.0], counter));
        node.receive(&yrs.encode(&[sensed.yaw_rate.to_degrees(), 3.0, 0.0], counter));
        if k % 2 == 0 {
            node.receive(&wss.encode(&[90.0, 90.0, 90.0, 90.0, 0.0], (k / 2 % 15) as u8));
        }
        if let Some(out) = node.poll(now, |_| sent += 1) {
            braked |= out.intervention;
        }
        let out = vdc.step(
            now,
            &VdcInputs {
                steer_sw: Some(0.35),
                yaw_rate: (k % 7 != 0).then_some(yaw),
                lateral_acceleration: Some(3.0),
                wheel_speeds: Some(sensed.wheel_speed),
            },
        );
        abs.step(now, [72.0, 50.0, 72.0, 72.0], out.brake_pa.map(|p| p + 5e6));
    }
    let after = allocations();
    assert!(braked, "the strategy ran through its braking path");
    assert!(sent >= 750, "frames were produced: {sent}");
    assert_eq!(after - before, 0, "allocations in the ECU cycles");
}
