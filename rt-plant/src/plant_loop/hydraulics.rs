//! The hydraulic unit between the brake demands and the wheel brakes: per wheel the
//! higher of the driver's pedal and the ESC's request on the bus, modulated by the ABS
//! where the car has one. The ABS lives here, at the hydraulic unit, as in a real car:
//! it runs on its own cycle from the wheel-speed sensors and never adds pressure.

use std::time::Duration;

use crate::ecu::abs::Abs;
use crate::ecu::params::AbsParams;

/// The hydraulic unit of one run.
#[derive(Debug, Clone)]
pub struct HydraulicUnit {
    abs: Option<Abs>,
    /// The ABS cycle in loop periods.
    abs_every: u64,
    pressure: [f64; 4],
    abs_active: bool,
}

impl HydraulicUnit {
    /// Without ABS: the wheels get the demand.
    pub fn direct() -> Self {
        HydraulicUnit {
            abs: None,
            abs_every: 1,
            pressure: [0.0; 4],
            abs_active: false,
        }
    }

    /// With the ABS of `params`, run every `params.cycle_s` (rounded to whole loop
    /// periods of `period_s`, at least one).
    pub fn with_abs(params: AbsParams, period_s: f64) -> Self {
        let abs_every = ((params.cycle_s / period_s).round() as u64).max(1);
        HydraulicUnit {
            abs: Some(Abs::new(params)),
            abs_every,
            pressure: [0.0; 4],
            abs_active: false,
        }
    }

    /// Whether the unit has an ABS.
    pub fn has_abs(&self) -> bool {
        self.abs.is_some()
    }

    /// Whether the ABS had a wheel under slip control in its last cycle.
    pub fn abs_active(&self) -> bool {
        self.abs_active
    }

    /// The wheel pressures [Pa] of loop period `k` at model time `t`, from the wheel
    /// speeds [rad/s] and the demand per wheel [Pa].
    pub fn apply(
        &mut self,
        k: u64,
        t: Duration,
        wheel_speeds: [f64; 4],
        demand: [f64; 4],
    ) -> [f64; 4] {
        match self.abs.as_mut() {
            None => self.pressure = demand,
            Some(abs) => {
                if k.is_multiple_of(self.abs_every) {
                    let out = abs.step(t, wheel_speeds, demand);
                    self.abs_active = out.active();
                    self.pressure = out.brake_pa;
                } else {
                    // Between ABS cycles the valves hold; a falling demand still
                    // lowers the pressure at once.
                    for (p, d) in self.pressure.iter_mut().zip(demand) {
                        *p = p.min(d);
                    }
                }
            }
        }
        self.pressure
    }
}
